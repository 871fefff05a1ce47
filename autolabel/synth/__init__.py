"""Synthetic field scenes and recordings with exact truth, their scoring, and the demo."""
