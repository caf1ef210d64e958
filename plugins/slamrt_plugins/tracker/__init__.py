"""The tracker role: the pose of the robot in the current local map, and when to trust it."""
