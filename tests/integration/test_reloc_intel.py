"""Relocalization on the real Intel log: a kidnapping merged back, the work it costs, and a
second session that starts turning on the spot in a corridor.

The kidnapped log is written here (``reloc_helpers.kidnapped_log``): 60 scans removed and no
odometry motion across the gap. The first runs use the real tracker, merger, validator,
optimizer and the ``global2d`` relocalizer, without a loop detector, so that every merge is the
relocalizer's; the last test runs the default configuration (loop closing on), as a user would.
Ground truth (the relations file) is read by the evaluation only. The relocalizer's cost is
checked in the unit its budget counts (place matches), which is the same on every machine.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
import pytest

from slamrt.eval.relations import INTEL_TIME_OFFSET, score_relations
from slamrt.io.carmen import CarmenLog
from slamrt.io.relations import read_relations
from slamrt.io.trajectory import read_tum
from slamrt.mapstore import MapStore
from slamrt.pipeline import run
from slamrt.posegraph.graph import EdgeKind
from slamrt.session import Session
from tests.unit.plugins.relocalizer.test_reloc_helpers import (
    config_text,
    entered_sequence,
    kidnapped_log,
    relations_outside,
    scan_times,
    split_log,
)


def _relations_error(out, relations) -> float:
    estimate = read_tum(out / "trajectory.tum")
    return score_relations(estimate, relations, time_offset=INTEL_TIME_OFFSET).trans_mean


class TimeBudget(Protocol):
    """What is read of the relocalizer's budget: its parameters and the units drawn so far."""

    per_frame: float
    burst: float
    spent: float


@dataclass
class BudgetUse:
    """One budget of the relocalizer (a new one at each ``reset``) and what was drawn from it."""

    budget: TimeBudget
    frames_searched: int = 0
    most_in_one_frame: float = 0.0


@dataclass
class SearchWork:
    """The relocalizer's search over a run: its budgets, in order."""

    budgets: list[BudgetUse] = field(default_factory=list)

    def use_of(self, budget: TimeBudget) -> BudgetUse:
        if not self.budgets or self.budgets[-1].budget is not budget:
            self.budgets.append(BudgetUse(budget))
        return self.budgets[-1]


def _run_watching_the_search(data: Path, out: Path, config: Path) -> SearchWork:
    """A whole run (outputs as ``slamrt run`` writes them), noting after every frame the
    relocalizer's budget, whether it searched (its board note) and the matches it ran."""
    work = SearchWork()
    session = Session.open(data, output_dir=out, config=config)
    relocalizer = session.components.component("relocalizer")
    last_note = None
    while True:
        budget, spent = relocalizer.budget, relocalizer.budget.spent
        if session.step() is None:
            break
        note = session.context.board.relocalization
        searched = note is not None and note is not last_note and note.searching
        last_note = note
        if relocalizer.budget is not budget:  # reset on this frame: a new, full budget
            budget, spent = relocalizer.budget, 0.0
        use = work.use_of(budget)
        use.frames_searched += int(searched)
        use.most_in_one_frame = max(use.most_in_one_frame, budget.spent - spent)
    session.close()
    return work


@pytest.fixture(scope="module")
def intel(shared_data, tmp_path_factory):
    log = shared_data / "intel" / "intel-corrected.log.gz"
    relations = shared_data / "intel" / "intel.relations"
    if not log.is_file() or not relations.is_file():
        pytest.skip(f"{log} or {relations} not found")
    folder = tmp_path_factory.mktemp("reloc-intel")
    (folder / "reloc.toml").write_text(config_text("global2d"))
    run(log, output_dir=folder / "uncut", config=folder / "reloc.toml", plot=False)
    cut = kidnapped_log(log, folder / "kidnapped.log", 300, 360)
    search = _run_watching_the_search(cut, folder / "kidnapped", folder / "reloc.toml")
    return folder, log, read_relations(relations), search


def test_kidnapping_gives_a_new_map_that_relocalizes_and_merges(intel) -> None:
    folder, log, relations, _ = intel
    out = folder / "kidnapped"
    entered = entered_sequence(out / "trace.jsonl")
    idle = [s for s, states in entered if "Idle" in states and s > 1]
    assert idle, "the kidnapping was not noticed"
    core = [s for s, states in entered if "Core" in states and s > idle[0]]
    assert core and {"Mapping", "Relocalize"} <= set(dict(entered)[core[0]])
    localized = [s for s, states in entered if "Localized" in states and s > core[0]]
    assert localized, "no relocalization after the kidnapping"
    summary = json.loads((out / "summary.json").read_text())
    starts = sum(1 for _, states in entered if "Core" in states)
    assert summary["maps"] < starts, "the maps started after losses were never merged"
    assert summary["edges_by_kind"]["relocalization"] >= 3
    error, uncut = _relations_error(out, relations), _relations_error(folder / "uncut", relations)
    print(f"relations error: kidnapped {error:.3f} m, uncut {uncut:.3f} m")
    assert error <= 1.2 * uncut


def test_the_relocalization_search_stays_within_its_match_budget(intel) -> None:
    """The kidnapped log: the relocalizer searches from the kidnapping on, and its work is what
    its budget (a token bucket counted in place matches) allows: at most ``ceil(burst)``
    matches on one frame, and over a budget's life (from one ``reset`` to the next) fewer than
    ``burst + per_frame x frames searched + 1`` (the last match may take the credit below zero,
    by less than one match). Wall time is printed, not asserted: it depends on the machine."""
    folder, _, _, search = intel
    reloc = json.loads((folder / "kidnapped" / "summary.json").read_text())
    spent = reloc["component_time_s"].get("relocalizer.relocalize", 0.0) / reloc["frames"]
    matches = sum(use.budget.spent for use in search.budgets)
    searched = sum(use.frames_searched for use in search.budgets)
    print(f"{matches:.0f} matches on {searched} frames searched; {1e3 * spent:.2f} ms per frame")
    assert searched > 0 and matches > 0, "the relocalizer never searched after the kidnapping"
    for use in search.budgets:
        b = use.budget
        assert use.most_in_one_frame <= math.ceil(b.burst)
        assert b.spent < b.burst + b.per_frame * use.frames_searched + 1.0


def test_kidnapping_under_the_default_config_is_as_accurate_as_the_uncut_run(
    intel, intel_default_run, tmp_path
) -> None:
    """The kidnapped log under the default configuration, against the default uncut run, both
    scored on the relations with neither end among the removed scans (no run has a pose there;
    the evaluation would fill them in from odometry that shows no motion). Measured (SuperLU):
    0.141 m vs 0.132 m (1.07x) on 2812 of the 2984 relations; Idle at the kidnapping, Core
    (Mapping and Relocalize) on the next frame, one map at the end."""
    folder, log, relations, _ = intel
    out = tmp_path / "kidnapped-default"
    run(folder / "kidnapped.log", output_dir=out, plot=False)
    entered = entered_sequence(out / "trace.jsonl")
    idle = [s for s, states in entered if "Idle" in states and s > 1]
    assert idle, "the kidnapping was not noticed"
    core = [s for s, states in entered if "Core" in states and s > idle[0]]
    assert core and {"Mapping", "Relocalize"} <= set(dict(entered)[core[0]])
    assert json.loads((out / "summary.json").read_text())["maps"] == 1
    times = scan_times(log)
    outside = relations_outside(relations, INTEL_TIME_OFFSET, times[300], times[360])
    assert len(outside) > 2500
    error = _relations_error(out, outside)
    uncut = _relations_error(intel_default_run, outside)
    print(f"relations outside the cut: kidnapped {error:.3f} m, uncut {uncut:.3f} m")
    assert error <= 1.2 * uncut


def _relocalization_errors(atlas_dir: Path, log: Path) -> list[float]:
    """Metres between each relocalization closure of a saved atlas and the log's reference
    relative pose (FLASER pose fields, evaluation only)."""
    atlas = MapStore(atlas_dir).load()
    reference = CarmenLog(log).reference_poses()
    stamps = np.array([t for t, _ in reference])

    def truth(node: int) -> np.ndarray:
        return reference[int(np.argmin(np.abs(stamps - atlas.graph.nodes[node].timestamp)))][1]

    errors = []
    for edge in atlas.graph.edges:
        if edge.kind == EdgeKind.RELOCALIZATION:
            expected = np.linalg.inv(truth(edge.source)) @ truth(edge.target)
            errors.append(float(np.linalg.norm(expected[:2, 3] - edge.measurement[:2, 3])))
    return errors


def test_a_session_turning_on_the_spot_in_a_corridor_merges_right(shared_data, tmp_path) -> None:
    """Session 1 on scans 0-649, session 2 from scan 650 (default configuration): session 2
    begins turning on the spot in a corridor, its first query nodes 0.2 m apart. Their pool
    is from one standpoint; with CHOLMOD it placed the corridor half a turn wrong (5.7 m off,
    its candidates leading their half turns by only 0.05 and 0.07 of ICP overlap) until such
    pools needed a ``standpoint_margin`` lead. Measured (CHOLMOD): merged at step 58, closures
    0.02-0.19 m off. Asserted: one map, every relocalization closure within 0.3 m of the
    reference, with either solver."""
    log = shared_data / "intel" / "intel-corrected.log.gz"
    if not log.is_file():
        pytest.skip(f"{log} not found")
    first = split_log(log, tmp_path / "s1.log", 0, 650)
    second = split_log(log, tmp_path / "s2.log", 650, 10**6)
    run(first, output_dir=tmp_path / "one", plot=False)
    run(second, output_dir=tmp_path / "two", plot=False, atlas_dir=tmp_path / "one" / "atlas")
    summary = json.loads((tmp_path / "two" / "summary.json").read_text())
    assert summary["maps"] == 1
    errors = _relocalization_errors(tmp_path / "two" / "atlas", log)
    print(f"relocalization closures, metres off: {sorted(errors)}")
    assert len(errors) >= 3 and max(errors) < 0.3, errors
