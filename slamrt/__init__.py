"""slamrt: a SLAM system whose modal behaviour is a statechart interpreted at run time."""

__version__ = "0.1.0"

__all__ = ["__version__"]
