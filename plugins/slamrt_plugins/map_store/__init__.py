"""The map store role: saves and loads the atlas."""
