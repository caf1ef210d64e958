"""Dry-run scripts: a YAML list of steps that set flags and send events to a chart.

A script stands in for the components: with the fake components (which never change a flag)
the flags come from the script. Format (see also ``slamrt dry-run --help``)::

    # tests/scripts/example.yaml
    - flags: {initialized: true}        # set before this step's events; others keep their value
    - flags: {able_to_track: true}
      events: [measurement]            # the default: one measurement
    - events: [measurement, measurement]
    - events: [interrupt]
      expect: [Final]                  # optional: the active states after the step
      note: user turns the robot off   # optional, ignored

Each step is a mapping with the optional keys ``flags`` (flag name -> true/false), ``events``
(a list of event names; ``measurement`` delivers a synthetic measurement, any other name is
sent as that event), ``expect`` (sorted or not: the exact set of active state ids after the
step) and ``note``. An empty mapping ``{}`` is one measurement. Every flag starts at the value
its plugin declares (``consistent_map`` true, the others false).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from slamrt.errors import ConfigError

_KEYS = ("flags", "events", "expect", "note")


@dataclass(frozen=True)
class ScriptStep:
    """One step of a dry-run script.

    Attributes:
        index: 0-based step number.
        flags: flag values to set before the events.
        events: events to send, in order.
        expect: the exact set of active states expected after the step, or None.
        note: free text, shown in reports.
        line: 1-based line of the step in the script file (0 when built in code).
    """

    index: int
    flags: Mapping[str, bool] = field(default_factory=dict)
    events: tuple[str, ...] = ("measurement",)
    expect: frozenset[str] | None = None
    note: str = ""
    line: int = 0


@dataclass(frozen=True)
class Script:
    """A parsed dry-run script."""

    steps: tuple[ScriptStep, ...]
    path: str = "<script>"


def load_script(path: str | Path) -> Script:
    """Read and check a dry-run script file.

    Raises:
        ConfigError: the file cannot be read or is not a list of valid steps; the message names
            the file, the line and the step.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read dry-run script: {exc.strerror}", path=path) from exc
    return parse_script(text, path=str(path))


def parse_script(text: str, *, path: str = "<script>") -> Script:
    """Parse a dry-run script from YAML text (see the module docstring for the format)."""
    try:
        root = yaml.compose(text)
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        raise ConfigError(f"dry-run script is not valid YAML: {exc}", path=path, line=line) from exc
    if data is None:
        data, lines = [], []
    elif not isinstance(data, list) or not isinstance(root, yaml.SequenceNode):
        raise ConfigError(
            "a dry-run script must be a YAML list of steps, e.g. '- flags: {able_to_track: true}'",
            path=path,
            line=1,
        )
    else:
        lines = [node.start_mark.line + 1 for node in root.value]
    steps = tuple(_step(i, raw, path, lines[i]) for i, raw in enumerate(data))
    return Script(steps=steps, path=path)


def script_from_steps(steps: Sequence[Mapping[str, Any]]) -> Script:
    """Build a script from Python data (the same shape as the YAML), for tests and benches."""
    return Script(steps=tuple(_step(i, raw, "<script>", 0) for i, raw in enumerate(steps)))


def _step(index: int, raw: Any, path: str, line: int) -> ScriptStep:
    def fail(detail: str) -> ConfigError:
        return ConfigError(f"step {index}: {detail}", path=path, line=line or None)

    if raw is None:
        raw = {}
    if not isinstance(raw, Mapping):
        raise fail(f"a step must be a mapping with keys {', '.join(_KEYS)}; got {raw!r}")
    unknown = sorted(str(k) for k in raw if k not in _KEYS)
    if unknown:
        raise fail(f"unknown key(s) {', '.join(unknown)}; a step may have {', '.join(_KEYS)}")
    flags = raw.get("flags") or {}
    if not isinstance(flags, Mapping):
        raise fail(f"'flags' must map flag names to true/false; got {flags!r}")
    for name, value in flags.items():
        if not isinstance(name, str) or not isinstance(value, bool):
            raise fail(f"'flags' must map flag names to true/false; got {name!r}: {value!r}")
    events = raw.get("events", ["measurement"])
    if isinstance(events, str):
        events = [events]
    if not isinstance(events, list) or not all(isinstance(e, str) and e for e in events):
        raise fail(f"'events' must be a list of event names; got {events!r}")
    expect = raw.get("expect")
    if expect is not None:
        if not isinstance(expect, list) or not all(isinstance(s, str) for s in expect):
            raise fail(f"'expect' must be a list of state ids; got {expect!r}")
        expect = frozenset(expect)
    note = raw.get("note", "")
    return ScriptStep(
        index=index,
        flags=dict(flags),
        events=tuple(events),
        expect=expect,
        note=str(note) if note is not None else "",
        line=line,
    )


def check_flags(script: Script, known: Mapping[str, bool]) -> None:
    """Refuse a script that sets a flag the run does not have (names the step and line)."""
    for step in script.steps:
        unknown = sorted(set(step.flags) - set(known))
        if unknown:
            raise ConfigError(
                f"step {step.index}: unknown flag(s) {', '.join(unknown)}; "
                f"known: {', '.join(sorted(known))}",
                path=script.path,
                line=step.line or None,
            )
