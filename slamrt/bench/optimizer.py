"""Benchmark of the pose-graph optimizer against gtsam's Levenberg-Marquardt on g2o files.

For each file, gtsam (optional extra ``bench``) reads the file with its own ``readG2o`` and runs
``LevenbergMarquardtOptimizer`` with default parameters from the file's vertices (from chained
odometry when the file has none, the same start as ours), with a tight prior on the first pose as
gauge. Ours runs from each requested initialisation. Both final estimates are scored by the same
function, :func:`slamrt.posegraph.problem.Problem.chi2` in the gtsam convention, in this run.
With ``repeat`` above 1 each optimizer runs that many times from the same start and the times
are medians (the estimates do not change between repeats); ``time ratio`` is ours over gtsam's.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from slamrt.errors import OptimizerError
from slamrt.posegraph.g2o import read_g2o
from slamrt.posegraph.gtsam_bridge import gtsam_available, gtsam_chi2, gtsam_factors, run_gtsam_lm
from slamrt.posegraph.optimize import optimize
from slamrt.posegraph.problem import Problem

DEFAULT_FOLDER = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "pose-graph-g2o"


@dataclass
class OursRun:
    """One run of our optimizer."""

    init: str
    chi2: float
    time_s: float
    iterations: int
    converged: bool
    gtsam_error_chi2: float | None = None  # 2 * gtsam's graph.error at our estimate
    solver: str = ""  # the sparse factorisation used: cholmod or superlu


@dataclass
class BenchRow:
    """One file's results; ``gtsam_*`` are None when gtsam is not installed."""

    file: str
    nodes: int
    edges: int
    start_chi2: float
    ours: list[OursRun] = field(default_factory=list)
    gtsam_chi2: float | None = None
    gtsam_time_s: float | None = None
    gtsam_iterations: int | None = None
    gtsam_error_chi2: float | None = None  # 2 * gtsam's graph.error at gtsam's estimate
    notes: list[str] = field(default_factory=list)

    def best(self) -> OursRun:
        return min(self.ours, key=lambda r: r.chi2)

    def ratio(self) -> float | None:
        """Our best chi2 over gtsam's (<= 1.001 is the target)."""
        if self.gtsam_chi2 is None:
            return None
        return self.best().chi2 / max(self.gtsam_chi2, 1e-300)

    def time_ratio(self) -> float | None:
        """The time of our best run over gtsam's (<= 1 is the target)."""
        if self.gtsam_time_s is None:
            return None
        return self.best().time_s / max(self.gtsam_time_s, 1e-300)


def _score(problem: Problem, mats: np.ndarray) -> float:
    from slamrt.posegraph.graph import Node, PoseGraph

    tmp = PoseGraph(problem.dim)
    tmp.nodes = {k: Node(k, mats[n]) for n, k in enumerate(problem.ids)}
    return problem.chi2(problem.state_of(tmp))


def bench_file(
    path: Path, inits: tuple[str, ...] = ("chordal",), use_gtsam: bool = True, repeat: int = 1
):
    """Benchmark one g2o file: ours from each init, gtsam LM from the file's start.

    Each optimizer runs ``repeat`` times from the same start; times are the medians.
    """
    if repeat < 1:
        raise OptimizerError(f"repeat must be at least 1, got {repeat}")
    data = read_g2o(path, repair_information=True)
    graph = data.graph
    problem = Problem(graph)
    start = {k: n.pose.copy() for k, n in graph.nodes.items()}
    row = BenchRow(
        path.name, len(graph.nodes), len(graph.edges), problem.chi2(problem.state_of(graph))
    )
    row.notes = list(data.warnings)
    repaired = any("nearest positive definite" in w for w in data.warnings)
    for init in inits:
        times = []
        for _ in range(repeat):
            for k, pose in start.items():
                graph.nodes[k].pose = pose.copy()
            res = optimize(graph, init=init)
            times.append(res.time_s)
        mats = np.stack([graph.nodes[k].pose for k in problem.ids])
        row.ours.append(
            OursRun(
                init,
                _score(problem, mats),
                float(np.median(times)),
                res.iterations,
                res.converged,
                solver=res.solver,
            )
        )
        if use_gtsam:
            factors = gtsam_factors(path, graph.dimension, problem, not repaired)
            row.ours[-1].gtsam_error_chi2 = gtsam_chi2(factors, problem, mats)
    if use_gtsam:
        times = []
        for _ in range(repeat):
            mats, elapsed, its = run_gtsam_lm(path, graph.dimension, problem, start, not repaired)
            times.append(elapsed)
        row.gtsam_chi2, row.gtsam_iterations = _score(problem, mats), its
        row.gtsam_time_s = float(np.median(times))
        factors = gtsam_factors(path, graph.dimension, problem, not repaired)
        row.gtsam_error_chi2 = gtsam_chi2(factors, problem, mats)
        if repaired:
            row.notes.append("gtsam given our repaired information (its readG2o keeps the bad one)")
    return row


def run_bench(
    folder: Path | None = None,
    inits: tuple[str, ...] = ("chordal",),
    progress=None,
    repeat: int = 1,
) -> tuple[list[BenchRow], list[str]]:
    """Benchmark every ``*.g2o`` file in ``folder``; returns the rows and notes."""
    folder = Path(folder or DEFAULT_FOLDER)
    files = sorted(folder.glob("*.g2o"), key=lambda p: p.name.lower())
    if not files:
        raise OptimizerError("no .g2o files found", path=folder)
    ok, note = gtsam_available()
    notes = [] if ok else [note]
    rows = []
    for path in files:
        if progress is not None:
            progress(path.name)
        rows.append(bench_file(path, inits, ok, repeat))
    return rows, notes


@dataclass
class OptimizerBench:
    """All rows of one bench run, with notes (e.g. gtsam missing)."""

    rows: list[BenchRow]
    notes: list[str]

    def as_json(self) -> dict:
        """A JSON-serialisable summary."""
        out = []
        for r in self.rows:
            d = asdict(r)
            d["best_init"] = r.best().init
            d["ratio_to_gtsam"] = r.ratio()
            d["time_ratio_to_gtsam"] = r.time_ratio()
            out.append(d)
        return {"files": out, "notes": self.notes, "target_ratio": 1.001}


def format_table(bench: OptimizerBench) -> str:
    """A plain-text table: one line per file and init, the best init marked ``*``."""
    head = (
        f"{'file':<20}{'nodes':>7}{'edges':>7}  {'init':<10}{'ours chi2':>18}{'ours s':>8}"
        f"{'it':>5}{'gtsam LM chi2':>18}{'gtsam s':>9}{'g it':>5}{'ratio':>11}{'t ratio':>9}"
    )
    lines = [head, "-" * len(head)]
    for r in bench.rows:
        best = r.best()
        for o in r.ours:
            g = r.gtsam_chi2
            ratio = "-" if g is None else f"{o.chi2 / max(g, 1e-300):.6f}"
            gt = r.gtsam_time_s
            tratio = "-" if gt is None else f"{o.time_s / max(gt, 1e-300):.2f}"
            lines.append(
                f"{r.file:<20}{r.nodes:>7}{r.edges:>7}  "
                f"{o.init + ('' if o.converged else '!'):<10}{o.chi2:>18.10g}{o.time_s:>8.2f}"
                f"{o.iterations:>5}{'-' if g is None else f'{g:.10g}':>18}"
                f"{'-' if r.gtsam_time_s is None else f'{r.gtsam_time_s:.2f}':>9}"
                f"{'-' if r.gtsam_iterations is None else r.gtsam_iterations:>5}"
                f"{ratio:>10}{'*' if o is best and len(r.ours) > 1 else ' '}{tratio:>9}"
            )
    lines.append("chi2: gtsam convention, computed by slamrt for both estimates; ! = not converged")
    lines.append("t ratio: our time over gtsam's (wall clock, medians over --repeat runs)")
    solvers = sorted({o.solver for r in bench.rows for o in r.ours if o.solver})
    if solvers:
        lines.append(f"our sparse factorisation: {', '.join(solvers)}")
    lines += [f"note: {r.file}: {n}" for r in bench.rows for n in r.notes]
    lines += [f"note: {n}" for n in bench.notes]
    return "\n".join(lines)


def register(bench_app: typer.Typer) -> None:
    """Add ``slamrt bench optimizer``."""

    @bench_app.command("optimizer")
    def optimizer_command(
        folder: Annotated[
            Path, typer.Option("--folder", file_okay=False, help="Folder of .g2o files.")
        ] = DEFAULT_FOLDER,
        init: Annotated[
            list[str], typer.Option("--init", help="Our start(s): chordal, file, odometry.")
        ] = ["chordal"],  # noqa: B006 - typer needs a list default
        as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
        repeat: Annotated[
            int, typer.Option("--repeat", min=1, help="Runs per optimizer; times are medians.")
        ] = 1,
    ) -> None:
        """Our optimizer vs gtsam's Levenberg-Marquardt on every g2o file (chi2: gtsam's).

        Example:

          slamrt bench optimizer --init chordal --init file --json

          slamrt bench optimizer --init file --repeat 3
        """
        progress = None if as_json else (lambda name: typer.echo(f"... {name}", err=True))
        rows, notes = run_bench(folder, tuple(init), progress=progress, repeat=repeat)
        bench = OptimizerBench(rows, notes)
        if as_json:
            typer.echo(json.dumps(bench.as_json()))
            return
        typer.echo(format_table(bench))
