"""Experiment matrices: many configs of the one training path, evaluated the same way."""
