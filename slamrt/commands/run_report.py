"""What ``slamrt run`` says about its input: the reader's options from the command line, the
reader, clock, topics and odometry chosen (at the start), and what was skipped or repaired (at
the end). A run that read no valid frame is an error naming the reasons."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from slamrt.errors import DataError


def with_reader_options(settings: Any, options: dict[str, Any]) -> Any:
    """``settings`` (a config, its path or None) with ``options`` over its ``[source]`` table."""
    options = {k: v for k, v in options.items() if v is not None}
    if not options:
        return settings
    from slamrt.config import SlamrtConfig, load_config

    config = settings if isinstance(settings, SlamrtConfig) else load_config(settings)
    source = config.source.model_copy(update={"options": {**config.source.options, **options}})
    return config.model_copy(update={"source": source})


def start_lines(source: Any) -> list[str]:
    """The reader and what it chose: format, clock, layout, topics, frames, odometry."""
    describe = getattr(source, "describe", None)
    info: dict[str, Any] = describe() if callable(describe) else {}
    name = info.get("reader", getattr(source, "name", type(source).__name__))
    shown = [
        f"{key} {value}"
        for key, value in info.items()
        if key not in ("reader", "path", "warnings", "layout_evidence") and value is not None
    ]
    lines = [f"reader {name}: " + ", ".join(shown)] if shown else [f"reader {name}"]
    if info.get("layout_evidence") and info.get("layout") != "no odometry":
        lines.append(f"  odometry layout: {info['layout']} ({info['layout_evidence']})")
    lines += [f"warning: {w}" for w in info.get("warnings", [])]
    return lines


def _counts(title: str, counts: dict[str, int]) -> list[str]:
    if not counts:
        return []
    total = sum(counts.values())
    return [f"{title}: {total}"] + [f"  {n} x {reason}" for reason, n in counts.items()]


def end_lines(output_dir: Path) -> list[str]:
    """Skipped frames and repaired parts of frames, by reason, from ``summary.json``."""
    summary = _summary(output_dir)
    source = summary.get("source", {})
    lines = _counts("frames skipped", source.get("skipped_by_reason", {}))
    lines += _counts("parts of frames left out", source.get("notes_by_reason", {}))
    return lines


def check_frames(result: Any, data: Path) -> None:
    """Raise when the run read no valid frame (the reasons from ``summary.json``).

    Raises:
        DataError: no frame was delivered and the run was not stopped by the user.
    """
    if result.frames or result.interrupted:
        return
    source = _summary(result.output_dir).get("source", {})
    reasons = source.get("skipped_by_reason", {})
    why = "; ".join(f"{n} x {reason}" for reason, n in reasons.items()) or "the data holds none"
    raise DataError(f"no valid frame read ({why})", path=data)


def _summary(output_dir: Path) -> dict[str, Any]:
    try:
        return json.loads((output_dir / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
