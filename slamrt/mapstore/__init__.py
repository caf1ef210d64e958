"""Saving and loading the atlas (a folder with a versioned manifest and hash-checked arrays), and
the settings a run gives its map store (``StoreRunSettings``)."""

from slamrt.mapstore.manifest import (
    FORMAT_NAME,
    FORMAT_VERSION,
    MANIFEST,
    UnreadableFormatError,
    check_compatible,
    read_manifest,
)
from slamrt.mapstore.settings import StoreRunSettings
from slamrt.mapstore.store import MapStore, load_atlas, save_atlas

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "MANIFEST",
    "MapStore",
    "StoreRunSettings",
    "UnreadableFormatError",
    "check_compatible",
    "load_atlas",
    "read_manifest",
    "save_atlas",
]
