"""The SLAM context: the one object every component operation receives.

The engine owns a single ``SlamContext`` for a run and hands it to each ``role.operation`` call.
Components read the current measurement and the atlas from it, leave results for each other on
the blackboard, and report status only through the flag-update mapping they return: they never
write ``ctx.flags`` themselves (the ``ComponentSet`` applies the updates it has checked).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from slamrt.measurement import Measurement


@dataclass
class SlamContext:
    """Shared state of one run, as components see it.

    Attributes:
        measurement: the measurement being handled (after the preprocessor), or None before the
            first one and for events that carry no datum (``interrupt``, ``reset``).
        frame: 0-based index of the current measurement (-1 before the first one).
        flags: current status flags, name -> value (standard ones plus plugin-declared ones).
        atlas: the maps and pose graph (a ``slamrt.atlas.Atlas``).
        blackboard: results components hand each other, e.g. ``"tracking"`` or
            ``"closure_candidates"``; keys are documented by the components that write them.
        config: the resolved run configuration (a ``slamrt.config.SlamrtConfig``) or None.
    """

    measurement: Measurement | None = None
    frame: int = -1
    flags: dict[str, bool] = field(default_factory=dict)
    atlas: Any = None
    blackboard: dict[str, Any] = field(default_factory=dict)
    config: Any = None
