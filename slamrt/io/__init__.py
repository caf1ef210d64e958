"""Data sources (readers) and writers for the formats of the field."""
