"""Robot models: the one place that knows where robot descriptions live and how they are ordered."""
