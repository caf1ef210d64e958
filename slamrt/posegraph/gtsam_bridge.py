"""A bridge to gtsam (optional extra ``bench``) for reference solutions of our pose graphs.

gtsam reads the g2o file itself (``readG2o``), so its information mapping is checked against
ours; when our reader had to repair information matrices, the factors are built from our graph
instead. The gauge is a prior with sigma 1e-6 on the first pose. Nothing here is used by the
optimizer itself.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from slamrt.posegraph.problem import Problem


def gtsam_available() -> tuple[bool, str]:
    """Whether gtsam imports, and a note saying why not."""
    try:
        import gtsam  # noqa: F401
    except Exception as exc:  # noqa: BLE001 - any import failure
        return False, f"gtsam not importable ({exc}); install the extra: pip install -e '.[bench]'"
    return True, ""


def gtsam_factors(path: Path, dim: int, problem: Problem, use_file: bool):
    """gtsam's factor graph: its own readG2o, or built from our (repaired) information."""
    import gtsam

    if use_file:
        return gtsam.readG2o(str(path), dim == 3)[0]
    graph = gtsam.NonlinearFactorGraph()
    ids = problem.ids
    for n in range(problem.i.size):
        a, b = ids[problem.i[n]], ids[problem.j[n]]
        noise = gtsam.noiseModel.Gaussian.Information(problem.omega[n])
        if dim == 2:
            z2 = gtsam.Pose2(problem.z.t[n, 0], problem.z.t[n, 1], float(problem.z.rot[n]))
            graph.add(gtsam.BetweenFactorPose2(a, b, z2, noise))
        else:
            z3 = gtsam.Pose3(gtsam.Rot3(problem.z.rot[n]), problem.z.t[n])
            graph.add(gtsam.BetweenFactorPose3(a, b, z3, noise))
    return graph


def run_gtsam_lm(path: Path, dim: int, problem: Problem, start_poses, use_file: bool):
    import gtsam

    graph = gtsam_factors(path, dim, problem, use_file)
    initial = gtsam.Values()
    first = problem.ids[0]
    for k in problem.ids:
        m = start_poses[k]
        if dim == 2:
            initial.insert(k, gtsam.Pose2(m[0, 3], m[1, 3], float(np.arctan2(m[1, 0], m[0, 0]))))
        else:
            initial.insert(k, gtsam.Pose3(gtsam.Rot3(m[:3, :3]), m[:3, 3]))
    if dim == 2:
        prior = gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)
        graph.add(gtsam.PriorFactorPose2(first, initial.atPose2(first), prior))
    else:
        prior = gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)
        graph.add(gtsam.PriorFactorPose3(first, initial.atPose3(first), prior))
    params = gtsam.LevenbergMarquardtParams()
    t0 = time.perf_counter()
    opt = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
    result = opt.optimize()
    elapsed = time.perf_counter() - t0
    mats = np.tile(np.eye(4), (len(problem.ids), 1, 1))
    for n, k in enumerate(problem.ids):
        if dim == 2:
            p = result.atPose2(k)
            mats[n] = _pose2_matrix(p.theta(), p.x(), p.y())
        else:
            mats[n] = result.atPose3(k).matrix()
    return mats, elapsed, int(opt.iterations())


def gtsam_chi2(graph, problem: Problem, mats: np.ndarray) -> float:
    """2 * gtsam's own graph error (without the prior) at the poses ``mats``."""
    import gtsam

    values = gtsam.Values()
    for n, k in enumerate(problem.ids):
        m = mats[n]
        if problem.dim == 2:
            values.insert(k, gtsam.Pose2(m[0, 3], m[1, 3], float(np.arctan2(m[1, 0], m[0, 0]))))
        else:
            values.insert(k, gtsam.Pose3(gtsam.Rot3(m[:3, :3]), m[:3, 3]))
    return 2.0 * graph.error(values)


def _pose2_matrix(theta: float, x: float, y: float) -> np.ndarray:
    m = np.eye(4)
    c, s = np.cos(theta), np.sin(theta)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:2, 3] = x, y
    return m
