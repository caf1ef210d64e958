"""The SLAM context: the one object every component operation receives.

The engine owns a single ``SlamContext`` for a run and hands it to each ``role.operation`` call.
Components read the current measurement and the atlas from it, leave typed records for each
other on the board (:mod:`slamrt.components.board`), and report status only through the
flag-update mapping they return: they never write ``ctx.flags`` themselves (the
``ComponentSet`` applies the updates it has checked).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from slamrt.atlas import Atlas
from slamrt.components.board import Board
from slamrt.errors import ComponentError
from slamrt.measurement import Measurement

if TYPE_CHECKING:  # slamrt.config imports the component registry
    from slamrt.config.model import SlamrtConfig


@dataclass
class SlamContext:
    """Shared state of one run, as components see it.

    Attributes:
        measurement: the measurement being handled (after the preprocessor), or None before the
            first one and for events that carry no datum (``interrupt``, ``reset``).
        frame: 0-based index of the current measurement (-1 before the first one).
        flags: current status flags, name -> value (standard ones plus plugin-declared ones).
        atlas: the maps and pose graph, or None before the run has one.
        board: the typed records components hand each other (:class:`Board`).
        config: the resolved run configuration, or None.
    """

    measurement: Measurement | None = None
    frame: int = -1
    flags: dict[str, bool] = field(default_factory=dict)
    atlas: Atlas | None = None
    board: Board = field(default_factory=Board)
    config: SlamrtConfig | None = None

    def require_atlas(self, operation: str) -> Atlas:
        """The atlas; raises ``ComponentError`` naming ``operation`` when there is none."""
        if self.atlas is None:
            raise ComponentError(f"{operation} needs ctx.atlas (an Atlas)")
        return self.atlas
