"""Refine labels from the image itself: cues, agreement, pose search, mount calibration."""
