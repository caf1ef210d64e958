"""The engine: feeds measurements to a chart and records a trace."""
