"""An example third-party slamrt plugin distribution (``slamrt-example-plugin``).

It registers one tracker through the entry point group ``slamrt.tracker``; see ``tracker``.
"""

__version__ = "0.1.0"
