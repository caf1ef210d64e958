"""The settings a run gives its map store: the saved atlas to start from, where to save, the trace.

A map store plugin whose ``Params`` derive from :class:`StoreRunSettings` gets these fields from
the run (``slamrt run``, :class:`slamrt.session.Session`), which knows its output folder and its
trace file; the rest of its parameters come from the config as for every plugin.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class StoreRunSettings(BaseModel):
    """Where a map store loads from and saves to, as the run sets them."""

    model_config = ConfigDict(extra="forbid")

    atlas_dir: str = Field(
        "", description="Folder of a saved atlas to start from (multi-session); empty = none."
    )
    output_dir: str = Field(
        "", description="Folder the atlas is saved in (set by the run); empty = do not save."
    )
    trace_path: str = Field(
        "", description="Trace file copied into the store on save (set by the run); empty = none."
    )
