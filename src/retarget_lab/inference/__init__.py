"""Using a fitted model on takes: retargeting, gap filling, plausibility checks, previews, pose suggestions."""
