"""Measures: the thesis' gaze measures, choice and influence, statistics and a study's tables."""
