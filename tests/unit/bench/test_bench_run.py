"""``slamrt bench run``: the whole pipeline against bare KISS-ICP on a short simulated drive.

Structure and sanity only (every role listed, positive finite ratios, latencies ordered,
each run's peak memory at least the memory it starts from, whatever ran before it in the
process); never a time threshold.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from slamrt.bench.run import ENGINE, bench_run
from slamrt.cli import app
from slamrt.components.roles import ROLES
from slamrt.errors import SlamrtError
from slamrt.sim.dataset import write_dataset
from slamrt.sim.scenario import load_scenario

WORLD = "walls:\n  - rect: [0, 0, 12, 6]\n  - {box: [5, 2, 6, 3]}\n  - {box: [9, 4, 10, 5]}\n"
SCENARIO = """\
world: w.yaml
start: [1, 1]
steps:
  - {label: "on", wait: 0.5}
  - {label: "drive", path: [[1, 4], [4, 4.5], [4, 1.2]], stop: true}
"""


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short simulated 2D laser drive (a room with two boxes)."""
    tmp = tmp_path_factory.mktemp("drive")
    (tmp / "w.yaml").write_text(WORLD, encoding="utf-8")
    (tmp / "s.yaml").write_text(SCENARIO, encoding="utf-8")
    return write_dataset(load_scenario(tmp / "s.yaml"), tmp / "sim", "laser2d")[0]


def _finite_positive(value: float) -> bool:
    return math.isfinite(value) and value > 0


def test_bench_run_measures_every_role_and_both_loops(drive: Path, tmp_path: Path) -> None:
    result = bench_run(drive, repeat=2, max_frames=30, workdir=tmp_path)
    assert result.frames == 30 and result.dimension == 2 and result.repeat == 2
    assert result.durability == "rename"
    assert result.sparse_solver in {"cholmod", "superlu"}
    assert len(result.runs) == 2
    for value in (result.ratio, result.ratio_cpu, result.ratio_with_final):
        assert _finite_positive(value)
    assert result.ratio_with_final <= result.ratio  # the end of the run only adds time
    for run in result.runs:
        assert _finite_positive(run.ratio) and _finite_positive(run.ratio_cpu)
        assert math.isclose(run.ratio, run.bare_s / run.pipeline_s)
        assert run.final_s > 0 and run.pipeline_cpu_s > 0 and run.bare_cpu_s > 0
        assert run.latency.p50_ms <= run.latency.p99_ms <= run.latency.max_ms
        assert run.latency.max_ms <= run.pipeline_s * 1000.0
        assert {"Init", "Mapping", "Final"} <= set(run.states)
        # every configured role is listed; the shares and the engine's rest add up to the loop
        assert set(ROLES) | {ENGINE} == set(run.roles)
        assert math.isclose(sum(r.share for r in run.roles.values()), 1.0, rel_tol=1e-6)
        assert math.isclose(
            sum(r.seconds for r in run.roles.values()), run.pipeline_s, rel_tol=1e-6
        )
        assert run.roles["tracker"].calls >= 30 and run.roles["preprocessor"].calls == 30
        assert run.roles["tracker"].operations["track"] > 0
    assert set(result.roles) == set(ROLES) | {ENGINE}
    for run in result.runs:  # the mark starts at the run's own resident memory, and never falls
        assert run.peak_rss_mb >= run.start_rss_mb > 0
    assert result.frames_rss_mb == result.runs[0].start_rss_mb
    assert result.peak_rss_mb >= result.frames_rss_mb > 0
    assert result.latency.max_ms == max(r.latency.max_ms for r in result.runs)
    assert not any(tmp_path.iterdir())  # the runs' outputs are removed


def test_bench_run_cli_json_and_table(drive: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    args = ["bench", "run", str(drive), "--repeat", "1", "--frames", "10"]
    done = runner.invoke(app, [*args, "--json", "--workdir", str(tmp_path)])
    assert done.exit_code == 0, done.output
    report = json.loads(done.output)
    assert report["frames"] == 10 and len(report["runs"]) == 1
    assert _finite_positive(report["ratio"])
    assert set(report["latency"]) == {"p50_ms", "p99_ms", "max_ms"}
    assert set(report["roles"]) == set(ROLES) | {ENGINE}
    table = runner.invoke(app, [*args, "--durability", "fsync", "--workdir", str(tmp_path)])
    assert table.exit_code == 0, table.output
    assert "checkpoints by fsync" in table.output and "tracker" in table.output


def test_bench_run_refuses_what_it_cannot_measure(drive: Path) -> None:
    with pytest.raises(SlamrtError, match="repeat"):
        bench_run(drive, repeat=0)
    with pytest.raises(SlamrtError, match="no measurements"):
        bench_run(drive, max_frames=0)
    with pytest.raises(SlamrtError, match="'rename' or 'fsync'"):
        bench_run(drive, durability="sometimes")


def test_the_fsync_policy_reaches_the_run(drive: Path, tmp_path: Path) -> None:
    config = tmp_path / "fsync.toml"
    config.write_text('[components.map_store]\ndurability = "fsync"\n', encoding="utf-8")
    assert bench_run(drive, repeat=1, max_frames=5, config=config).durability == "fsync"
    overridden = bench_run(drive, repeat=1, max_frames=5, config=config, durability="rename")
    assert overridden.durability == "rename"


def test_bench_run_lists_its_slowest_frames_with_their_roles(drive: Path, tmp_path: Path) -> None:
    result = bench_run(drive, repeat=1, max_frames=30, workdir=tmp_path)
    (run,) = result.runs
    assert run.cpu_latency is not None and result.cpu_latency is not None
    assert run.cpu_latency.p50_ms <= run.cpu_latency.p99_ms <= run.cpu_latency.max_ms
    assert len(run.slowest) == 1  # 1% of 30 frames, at least one
    slow = run.slowest[0]
    assert 0 <= slow.frame < 30 and math.isclose(slow.ms, run.latency.max_ms)
    assert "tracker" in slow.roles and all(ms >= 0.5 for ms in slow.roles.values())
    assert sum(slow.roles.values()) <= slow.ms * (1 + 1e-9)
    assert result.slowest_roles and 0.0 < sum(result.slowest_roles.values()) <= 1.0 + 1e-9
    assert json.loads(json.dumps(result.as_json()))["runs"][0]["slowest"][0]["frame"] == slow.frame


def test_slowest_frames_are_the_slowest_share_slowest_first() -> None:
    from slamrt.bench.run import slow_shares, slowest_frames

    wall = [0.001 * (k % 7) for k in range(250)]  # 3 slowest: 1% of 250, rounded up
    roles = [{"tracker": w / 2, "loop_detector": w / 4, "map_store": 1e-5} for w in wall]
    frames = slowest_frames(wall, wall, roles)
    assert [f.frame for f in frames] == [6, 13, 20]  # ties: the earlier frame first
    # map_store's 0.01 ms is below SLOW_ROLE_MS: left out, and not counted as the engine's
    assert frames[0].roles == pytest.approx({"tracker": 3.0, "loop_detector": 1.5, ENGINE: 1.49})
    assert slow_shares(frames) == pytest.approx(
        {"tracker": 0.5, "loop_detector": 0.25, ENGINE: 1.49 / 6}
    )


def test_peak_memory_is_at_least_the_start_whatever_ran_before(drive: Path) -> None:
    # Garbage only the cycle collector frees, of small blocks glibc keeps after freeing: what a
    # test run earlier in the same process leaves. The bench frees it before each run, so the
    # figures it reports from must be read after that, not before.
    junk: list[object] = [bytearray(1000) for _ in range(100_000)]  # about 100 MB
    junk.append(junk)
    del junk
    result = bench_run(drive, repeat=1, max_frames=5)
    (run,) = result.runs
    assert run.peak_rss_mb >= run.start_rss_mb > 0
    assert result.peak_rss_mb >= result.frames_rss_mb > 0
