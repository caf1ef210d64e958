"""A SLAM run from data to outputs, the loop behind ``slamrt run``: a whole dataset fed to a
:class:`~slamrt.session.Session`.

``run()`` opens the session (configuration, components, chart, ``config.toml``), feeds it
every measurement, stops after the current one when the caller asks (``StopRequest``, set by
the CLI's signal handlers), and closes it: ``interrupt`` at the end of the data or on a stop,
then the outputs. Whatever happens (a bad frame, a failing component, Ctrl-C), the atlas
computed so far is saved.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

from slamrt.config import SlamrtConfig
from slamrt.engine.trace import StepRecord
from slamrt.errors import SlamrtError
from slamrt.runresult import RunResult
from slamrt.session import Session

__all__ = ["ProgressFn", "RunResult", "StopRequest", "run"]

#: Called after every measurement with the step record and the number of frames so far.
ProgressFn = Callable[[StepRecord, int], None]


class StopRequest:
    """A thread-safe flag the CLI's signal handlers set to ask the run to stop."""

    def __init__(self) -> None:
        self._event = threading.Event()

    def set(self) -> None:
        """Ask the run to stop after the current measurement."""
        self._event.set()

    def is_set(self) -> bool:
        """Whether a stop was asked for."""
        return self._event.is_set()


def run(
    data: str | Path,
    *,
    output_dir: str | Path,
    config: SlamrtConfig | str | Path | None = None,
    chart: str | Path | None = None,
    data_format: str | None = None,
    atlas_dir: str | Path | None = None,
    stop: StopRequest | None = None,
    progress: ProgressFn | None = None,
    plot: bool = True,
    on_open: Callable[[Session], None] | None = None,
) -> RunResult:
    """Run SLAM on ``data`` and write every output into ``output_dir``.

    Args:
        data: a log, a bag or a folder of scans (see ``slamrt.io.sources``).
        output_dir: the results folder (created).
        config: a resolved config, the path of a TOML config, or None for the defaults.
        chart: a chart file or shipped chart name that overrides the config's.
        data_format: a reader name that overrides sniffing.
        atlas_dir: a saved atlas to start from (multi-session).
        stop: set by the caller (signal handlers) to deliver ``interrupt`` after this frame.
        progress: called after every measurement with the step record and the frame count.
        plot: draw ``map.png``.
        on_open: called with the session once it is open, before the first measurement.

    Raises:
        SlamrtError: bad config, chart, data or a failing component. The atlas computed until
            then is saved in ``output_dir/atlas`` before the error propagates.
    """
    session = Session.open(
        data,
        output_dir=output_dir,
        config=config,
        chart=chart,
        data_format=data_format,
        atlas_dir=atlas_dir,
        plot=plot,
    )
    if on_open is not None:
        on_open(session)
    try:
        for measurement in session.measurements:
            if session.is_terminated:
                break
            if stop is not None and stop.is_set():
                session.interrupt()
                break
            record = session.step(measurement)
            if progress is not None and record is not None:
                progress(record, session.frames)
    except SlamrtError as exc:  # close() saves the atlas, writes the outputs, raises it
        if session.failure is None:
            session.failure = exc  # the reader's error (a chart step's is kept already)
    return session.close()
