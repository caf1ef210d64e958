"""A live view of a run with Rerun (``slamrt run DATA --viz [FILE.rrd]``; extra ``slamrt[viz]``).

:class:`RerunView` is fed one chart step at a time (the run's progress callback) and logs, on
the ``frame`` timeline (and ``data_time``, the measurement clock in seconds):

* ``world/scan``: this frame's cleaned scan, placed at its tracked pose (frames without a pose
  are not drawn);
* ``world/map``: the current map's local-map points, logged again when a local map is added or
  the graph changes (a closure, a merge), thinned to :data:`MAX_MAP_POINTS`;
* ``world/trajectory``: the current map's poses coloured by the chart state they were tracked
  in (an annotation context names the states), logged with the map;
* ``world/pose``: the latest pose;
* ``chart/state``: the active leaf states, a ``StateChange`` (the viewer's state timeline);
* ``chart/transitions``: one text line per step that changed states.

A target of ``None`` or ``"live"`` spawns the Rerun viewer; a path records to an ``.rrd`` file
for ``rerun FILE.rrd`` later. ``rerun-sdk`` is imported only here, when a view is opened.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from slamrt.errors import ConfigError

#: local-map points logged at most per map update (evenly thinned beyond it)
MAX_MAP_POINTS = 20_000
#: colours of the states, in order of first appearance (RGB)
PALETTE = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
]
LIVE = "live"


def _rerun() -> Any:
    try:
        import rerun as rr
    except ImportError as exc:
        raise ConfigError(
            "--viz needs the Rerun SDK: pip install 'slamrt[viz]' (rerun-sdk)"
        ) from exc
    return rr


def check_target(target: str | Path | None) -> None:
    """Refuse a view that cannot open: no Rerun SDK, or no folder for the recording.

    Raises:
        ConfigError: what is missing.
    """
    _rerun()
    if target is not None and str(target) != LIVE:
        folder = Path(target).parent
        if not folder.is_dir():
            raise ConfigError(f"--viz {target}: folder {folder} does not exist")


class RerunView:
    """Log a session's frames, maps, trajectory and chart states to Rerun.

    Args:
        session: the running :class:`~slamrt.session.Session` (its atlas, measurement, chart).
        target: ``None`` / ``"live"`` for the viewer, else the ``.rrd`` file to write.
    """

    def __init__(self, session: Any, target: str | Path | None = None) -> None:
        rr = _rerun()
        self.rr, self.session = rr, session
        self.stream = rr.RecordingStream("slamrt")
        if target is None or str(target) == LIVE:
            self.path: Path | None = None
            self.stream.spawn()
        else:
            check_target(target)
            self.path = Path(target)
            self.stream.save(str(self.path))
        self.colours: dict[str, int] = {}
        self._map_key: tuple[int, int, int] = (-1, -1, -1)
        self._last_states = ""
        self.frames = 0
        self.stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._log_states(session.configuration)

    # -- feeding ------------------------------------------------------------------------------

    def step(self, record: Any) -> None:
        """Log what the step ``record`` changed (call after every measurement step)."""
        rr, atlas = self.rr, self.session.context.atlas
        self.frames += 1
        self.stream.set_time("frame", sequence=self.frames)
        if isinstance(getattr(record, "time", None), int | float):
            self.stream.set_time("data_time", duration=float(record.time))
        configuration = getattr(record, "configuration", None) or self.session.configuration
        self._log_states(configuration)
        if record.entered or record.exited:
            line = f"exited {', '.join(record.exited) or '-'}; entered {', '.join(record.entered)}"
            self.stream.log("chart/transitions", rr.TextLog(line))
        if atlas is None:
            return
        pose = self._pose_now(atlas, record)
        if pose is not None:
            self._log_scan(pose)
            self.stream.log("world/pose", self._points(pose[None, :2, 3], radii=0.15))
        key = (len(atlas.local_maps), len(atlas.graph.edges), atlas.current_map)
        if key != self._map_key:
            self._map_key = key
            self._log_map(atlas)

    def close(self) -> None:
        """Log the final map and trajectory, then finish the recording."""
        atlas = self.session.context.atlas
        if atlas is not None:
            self._log_map(atlas)
        self.stream.flush()
        self.stream.disconnect()

    # -- inside -------------------------------------------------------------------------------

    def _points(self, xy: np.ndarray, **kwargs: Any) -> Any:
        return self.rr.Points2D(np.asarray(xy, dtype=np.float32), **kwargs)

    def _leaves(self, configuration: Any) -> str:
        chart = self.session.engine.chart
        states = set(configuration)
        parents = {s.parent for s in chart.states.values() if s.id in states and s.parent}
        return "+".join(sorted(s for s in states if s not in parents))

    def _log_states(self, configuration: Any) -> None:
        leaves = self._leaves(configuration)
        if leaves != self._last_states:
            self._last_states = leaves
            self.stream.log("chart/state", self.rr.StateChange(state=leaves or "(none)"))

    def _pose_now(self, atlas: Any, record: Any) -> np.ndarray | None:
        if not atlas.trajectory or not isinstance(getattr(record, "time", None), int | float):
            return None
        sample = atlas.trajectory[-1]
        if abs(sample.timestamp - float(record.time)) > 1e-6:
            return None  # no pose for this frame (Init, lost)
        return np.asarray(atlas.global_pose(sample))

    def _log_scan(self, pose: np.ndarray) -> None:
        measurement = self.session.context.measurement
        points = getattr(measurement, "points", None)
        if points is None or not len(points):
            return
        world = np.asarray(points, dtype=float) @ pose[:3, :3].T + pose[:3, 3]
        self.stream.log("world/scan", self._points(world[:, :2], radii=0.03, colors=(230, 80, 60)))

    def _class(self, state: str) -> int:
        if state not in self.colours:
            self.colours[state] = len(self.colours)
            self.stream.log(
                "world/trajectory",
                self.rr.AnnotationContext(
                    [
                        (index, name or "(none)", PALETTE[index % len(PALETTE)])
                        for name, index in self.colours.items()
                    ]
                ),
                static=True,
            )
        return self.colours[state]

    def _log_map(self, atlas: Any) -> None:
        current = atlas.current_map
        points = atlas.map_points(current)
        if len(points) > MAX_MAP_POINTS:
            points = points[np.linspace(0, len(points) - 1, MAX_MAP_POINTS).astype(int)]
        self.stream.log("world/map", self._points(points[:, :2], radii=0.02, colors=(60, 60, 60)))
        nodes = atlas.graph.nodes
        samples = [s for s in atlas.trajectory if nodes[s.node_id].map_id == current]
        if samples:
            xy = np.array([atlas.global_pose(s)[:2, 3] for s in samples])
            classes = [self._class(s.state) for s in samples]
            self.stream.log("world/trajectory", self._points(xy, radii=0.05, class_ids=classes))
