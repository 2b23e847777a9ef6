"""Capture sessions and rigs: the embedded and rig sessions, their shared capture steps, shapes, naming, pose choice."""
