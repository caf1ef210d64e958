"""The initializer role: waits for the first measurements a tracker can start from."""
