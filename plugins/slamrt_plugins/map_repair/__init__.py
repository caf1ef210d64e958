"""The map repair role: finds and removes the closure pool that corrupted the map."""
