"""The engine: feeds measurements to a chart and records a trace.

- :mod:`slamrt.engine.engine`: :class:`Engine`, the loop around one chart and one component set;
- :mod:`slamrt.engine.fastpath`: the per-configuration shortcut for measurements that change
  nothing;
- :mod:`slamrt.engine.trace`: step and error records, JSON-lines traces;
- :mod:`slamrt.engine.script` and :mod:`slamrt.engine.dryrun`: dry runs of a chart with the
  fake components, driven by a YAML script of flags and events.
"""

from slamrt.engine.engine import Engine
from slamrt.engine.trace import ErrorRecord, StepRecord, Trace, TransitionRecord, read_trace

__all__ = ["Engine", "ErrorRecord", "StepRecord", "Trace", "TransitionRecord", "read_trace"]
