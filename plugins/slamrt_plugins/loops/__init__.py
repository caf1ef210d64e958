"""Loop closing: the loop detector and loop validator roles, 2D and 3D, and Localized mode."""
