"""Detectors that turn frames into ``Tracker.update`` rows (a video without detections)."""
