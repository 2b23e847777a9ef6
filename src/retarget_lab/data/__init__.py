"""Capture sessions and rigs: the embedded and rig sessions, shapes and naming, training-pose selection."""
