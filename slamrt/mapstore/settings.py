"""The settings a run gives its map store: the saved atlas to start from, where to save, the trace.

A map store plugin whose ``Params`` derive from :class:`StoreRunSettings` gets these fields from
the run (``slamrt run``, :class:`slamrt.session.Session`), which knows its output folder and its
trace file; a config file cannot set them (the loader refuses the keys); the rest of its
parameters come from the config as for every plugin.
"""

from __future__ import annotations

from pydantic import ConfigDict, Field

from slamrt.config.types import ParamsModel


class StoreRunSettings(ParamsModel):
    """Where a map store loads from and saves to, as the run sets them.

    These are run settings (``exclude=True``): a config file cannot set them, so output paths
    come from ``-o`` and a saved atlas from ``--atlas`` only, and ``config.toml`` lists them in a
    comment, not in its tables.
    """

    model_config = ConfigDict(extra="forbid")

    atlas_dir: str = Field(
        "",
        exclude=True,
        description="Folder of a saved atlas to start from (set by the run from --atlas); "
        "empty = none.",
    )
    output_dir: str = Field(
        "",
        exclude=True,
        description="Folder the atlas is saved in (set by the run from -o); empty = do not save.",
    )
    trace_path: str = Field(
        "",
        exclude=True,
        description="Trace file copied into the store on save (set by the run: the run's own "
        "trace under -o); empty = none.",
    )
