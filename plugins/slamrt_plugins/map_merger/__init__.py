"""The map merger role: cuts the tracked stream into local maps and grows the pose graph."""
