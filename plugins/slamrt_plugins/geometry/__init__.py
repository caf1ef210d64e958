"""Geometry shared by every role: rigid transforms, ICP, likelihood grids, free-space grids."""
