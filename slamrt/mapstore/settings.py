"""The settings a run gives its map store (the saved atlas to start from, where to save, the
trace) and how durable its saves are.

A map store plugin whose ``Params`` derive from :class:`StoreRunSettings` gets these fields from
the run (``slamrt run``, :class:`slamrt.session.Session`), which knows its output folder and its
trace file; a config file cannot set them (the loader refuses the keys); the rest of its
parameters come from the config as for every plugin. :class:`StoreDurability` holds the config
settings of how saves reach the disk (``durability`` for mid-run checkpoints; the final save is
flushed to disk), for a plugin whose ``Params`` derive from it too.
"""

from __future__ import annotations

from typing import Literal

from pydantic import ConfigDict, Field

from slamrt.config.types import ParamsModel

#: How a mid-run checkpoint reaches the disk: ``"rename"`` (write, then rename over the old
#: name) or ``"fsync"`` (the same, each file and folder flushed to disk before it counts).
Durability = Literal["rename", "fsync"]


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


class StoreDurability(ParamsModel):
    """How a map store's saves reach the disk (config settings).

    Every save writes each file under a temporary name and renames it over the final one, the
    manifest last, so a reader sees the previous checkpoint or the new one, never half of one.
    A process killed at any moment (SIGKILL, out of memory, a crash) cannot undo a rename: the
    written data is in the kernel's page cache and reaches the disk after the process is gone.
    Only a power loss or an operating-system crash before the kernel writes it back can lose
    it; flushing with fsync protects against that, at the cost of waiting for the disk.
    """

    model_config = ConfigDict(extra="forbid")

    durability: Durability = Field(
        "rename",
        description="Mid-run checkpoints: 'rename' = written then renamed, not flushed (a killed "
        "process leaves the last checkpoint, which loads; a power loss or an OS crash during "
        "the run may leave no loadable checkpoint); 'fsync' = every file and folder flushed to "
        "disk before the manifest names it (also survives a power loss; each checkpoint waits "
        "for the disk). The final save is flushed either way.",
    )
    fsync: bool = Field(
        True,
        description="Flush the final save (and fsync checkpoints) to disk; false = never flush "
        "(only for throw-away runs: a power loss may lose the saved atlas).",
    )

    def fsyncs(self, *, final: bool) -> bool:
        """Whether a save is flushed to disk: the final one (``final``), or a mid-run
        checkpoint with ``durability = "fsync"``; none when ``fsync`` is false."""
        return self.fsync and (final or self.durability == "fsync")
