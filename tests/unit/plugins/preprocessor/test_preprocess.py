"""The built-in preprocessor plugin: filtering, downsampling, normals, deskew, cost."""

from __future__ import annotations

from dataclasses import replace
from importlib.metadata import entry_points

import numpy as np
import pytest
from pydantic import ValidationError
from scipy.linalg import expm
from slamrt_plugins.preprocessor.cleaner import Preprocessor, PreprocessParams, voxel_select

from slamrt.components.context import SlamContext
from slamrt.measurement import Measurement
from tests.unit.plugins.records import tracking_result


def run(points: np.ndarray, dimension: int = 3, times=None, tracking=None, **params):
    pre = Preprocessor(PreprocessParams(**params), SlamContext())
    m = Measurement(0, 0.0, points, dimension=dimension)
    if times is not None:
        m.point_times = times
    ctx = SlamContext(measurement=m)
    ctx.board.tracking = tracking
    assert pre.process(ctx) is None
    return ctx, pre, m


def test_registered_as_default_preprocessor() -> None:
    (ep,) = [e for e in entry_points(group="slamrt.preprocessor") if e.name == "default"]
    assert ep.load() is Preprocessor
    assert Preprocessor.role == "preprocessor" and Preprocessor.operations == ("process",)
    assert "description" in PreprocessParams.model_json_schema()["properties"]["voxel_size"]
    with pytest.raises(ValidationError):
        PreprocessParams(min_rang=1.0)


def test_non_finite_and_range_limits() -> None:
    pts = np.array([[0.1, 0, 0], [1, 0, 0], [np.nan, 0, 0], [5, 0, 0], [np.inf, 1, 0], [50, 0, 0]])
    ctx, pre, raw = run(pts, min_range=0.5, max_range=10.0)
    np.testing.assert_array_equal(ctx.measurement.points, [[1, 0, 0], [5, 0, 0]])
    assert raw.points.shape == (6, 3)  # the raw measurement is untouched
    report = ctx.board.preprocess
    assert report is not None
    assert report.removed == {"non_finite": 2, "no_return": 0, "range": 2, "voxel": 0}
    assert (report.input, report.kept) == (6, 2)
    assert pre.totals["range"] == 2
    ctx, _, _ = run(pts)  # defaults: only non-finite points go
    assert len(ctx.measurement.points) == 4


def test_voxel_first_and_mean() -> None:
    pts = np.array([[0.1, 0.1, 0], [0.3, 0.1, 0], [1.2, 0, 0], [0.2, 0.2, 0]])
    kept, order, _ = voxel_select(pts, 1.0, "first")
    np.testing.assert_array_equal(order, [0, 2])
    mean, _, _ = voxel_select(pts, 1.0, "mean")
    np.testing.assert_allclose(sorted(mean[:, 0]), [0.2, 1.2])
    times = np.array([0.0, 0.2, 0.5, 0.4])
    ctx, _, _ = run(pts, times=times, voxel_size=1.0, deskew=False)
    np.testing.assert_array_equal(ctx.measurement.point_times, [0.0, 0.5])
    assert ctx.board.preprocess.removed["voxel"] == 2


def test_2d_normals_face_the_sensor() -> None:
    y = np.linspace(-1, 1, 21)
    wall = np.stack([np.full_like(y, 2.0), y, np.zeros_like(y)], axis=1)
    wall = np.vstack([wall, [[9.0, 1.0, 0.0]]])  # a far point: its neighbour gap is too big
    ctx, _, _ = run(wall, dimension=2, normals=True)
    n = ctx.board.preprocess.normals
    np.testing.assert_allclose(n[1:20], np.tile([-1.0, 0.0, 0.0], (19, 1)), atol=1e-12)
    assert np.isnan(n[[0, -1, -2]]).all()


def test_deskew_with_previous_motion() -> None:
    rng = np.random.default_rng(1)
    world = rng.uniform(-10, 10, (500, 3))
    times = np.sort(rng.uniform(0, 1, 500))
    twist = np.zeros((4, 4))
    twist[:3, :3] = [[0, -0.2, 0.05], [0.2, 0, -0.1], [-0.05, 0.1, 0]]  # rotation rates
    twist[:3, 3] = [1.0, 0.3, 0.1]

    def pose(t: float) -> np.ndarray:
        return expm(t * twist)

    observed = np.array(
        [(np.linalg.inv(pose(t)) @ np.append(w, 1))[:3] for w, t in zip(world, times, strict=True)]
    )
    expected = (np.linalg.inv(pose(0.5)) @ np.c_[world, np.ones(500)].T).T[:, :3]
    tracking = tracking_result(delta=pose(1.0))
    ctx, _, _ = run(observed, times=times, tracking=tracking)
    assert ctx.board.preprocess.deskewed
    np.testing.assert_allclose(ctx.measurement.points, expected, atol=1e-9)
    ctx, _, _ = run(observed, times=times, tracking=replace(tracking, ok=False))
    assert not ctx.board.preprocess.deskewed  # a failed frame gives no motion
    np.testing.assert_array_equal(ctx.measurement.points, observed)


def test_no_measurement_is_a_no_op() -> None:
    pre = Preprocessor(PreprocessParams(), SlamContext())
    ctx = SlamContext()
    assert pre.process(ctx) is None and ctx.measurement is None


def test_range_limits_on_a_full_3d_scan() -> None:
    """A scan of LiDAR size (120 000 points) keeps exactly the points within the range limits
    (its cost is a benchmark's business, not a test's)."""
    pts = np.random.default_rng(0).uniform(-50, 50, (120_000, 3))
    ctx, _, _ = run(pts, min_range=1.0, max_range=80.0)
    distance = np.linalg.norm(pts, axis=1)
    np.testing.assert_array_equal(
        ctx.measurement.points, pts[(distance >= 1.0) & (distance <= 80.0)]
    )
