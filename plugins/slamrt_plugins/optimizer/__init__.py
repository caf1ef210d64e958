"""The global optimizer role: optimizes the atlas and judges whether the map is consistent."""
