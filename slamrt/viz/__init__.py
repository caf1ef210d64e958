"""Views of a running session (the live viewer behind ``slamrt run --viz``)."""
