"""The 2D/3D simulator: worlds, sensors, scenarios. Produces sensor data and world events only."""
