"""Configs as hostile input: every numeric parameter of every registered component's ``Params``
(enumerated through the registry) with 0, -1, a huge value (1e308, 10**23), inf, -inf and nan.

Each value is either refused with a ``ConfigError`` naming the key (``components.<role>.<key>``)
and its line, or accepted, and then a short run on a tiny simulated 2D drive (3D too for the
tracker and the map merger) must end with its frames run or a ``SlamrtError``: never a native
abort or another exception. The accepted values run in a subprocess (``params_worker.py``), so
an abort fails the test instead of killing pytest. The default suite validates every field and
runs the accepted values of two fields per role in one config; ``-m slow`` runs every field's,
one field per role per config. Files that are not UTF-8 TOML, nest too deep or name paths
outside the run: ``tests/unit/config/test_config_hostile.py``.
"""

from __future__ import annotations

import functools
import json
import math
import subprocess
import sys
import typing
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import tomli_w
from pydantic import BaseModel

from slamrt.components import registry
from slamrt.components.roles import ROLES
from slamrt.config import load as config_load
from slamrt.config import parse_config
from slamrt.config.load import _params_model
from slamrt.config.model import DEFAULT_PLUGINS
from slamrt.errors import ConfigError

WORKER = Path(__file__).with_name("params_worker.py")
#: The hostile values of float and integer fields.
FLOAT_VALUES: tuple[float, ...] = (0.0, -1.0, 1e308, math.inf, -math.inf, math.nan)
INT_VALUES: tuple[int | float, ...] = (0, -1, 10**23, math.inf, -math.inf, math.nan)
#: A room with two boxes, driven for a few metres (as in tests/unit/test_run_paths.py).
WORLD = "walls:\n  - rect: [0, 0, 12, 6]\n  - {box: [5, 2, 6, 3]}\n  - {box: [9, 4, 10, 5]}\n"
SCENARIO = """\
world: w.yaml
start: [1, 1]
steps:
  - {label: "on", wait: 0.5}
  - {label: "drive", path: [[1, 4], [4, 4.5]], stop: true}
"""
#: Frames of each short run: enough for the tracker, the map merger and the first local maps.
FRAMES = 30


@dataclass(frozen=True)
class NumericField:
    """One numeric parameter: its role, plugin, key path inside the role table and kind."""

    role: str
    plugin: str
    key: tuple[str, ...]
    kind: str  # "float" or "int"
    in_list: bool

    @property
    def dotted(self) -> str:
        return ".".join(("components", self.role, *self.key))

    def table(self, value: float) -> dict[str, Any]:
        """The ``components`` table setting this field to ``value``."""
        leaf: dict[str, Any] = {self.key[-1]: [value] if self.in_list else value}
        for part in reversed(self.key[:-1]):
            leaf = {part: leaf}
        return {self.role: {"plugin": self.plugin, **leaf}}

    def toml(self, value: float) -> str:
        """A config setting this field to ``value``."""
        return tomli_w.dumps({"components": self.table(value)})

    def values(self) -> tuple[float, ...]:
        return FLOAT_VALUES if self.kind == "float" else INT_VALUES


def _kind(annotation: Any) -> tuple[str, bool] | None:
    """("float" | "int", inside a list) for a numeric annotation, else None."""
    args = [a for a in (typing.get_args(annotation) or (annotation,)) if a is not type(None)]
    if typing.get_origin(annotation) in (list, tuple):
        inner = [_kind(a) for a in args if a is not Ellipsis]
        return (inner[0][0], True) if inner and inner[0] is not None else None
    if float in args:
        return "float", False
    if int in args and bool not in args:
        return "int", False
    return None


def _walk(model: type[BaseModel], key: tuple[str, ...]) -> Iterator[tuple[tuple[str, ...], Any]]:
    for name, field in model.model_fields.items():
        if field.exclude:  # a run setting: not a config key
            continue
        args = typing.get_args(field.annotation) or (field.annotation,)
        nested = [a for a in args if isinstance(a, type) and issubclass(a, BaseModel)]
        if nested:
            yield from _walk(nested[0], (*key, field.alias or name))
        else:
            yield (*key, field.alias or name), field.annotation


def numeric_fields() -> list[NumericField]:
    """Every numeric field of every registered plugin's Params, nested models included."""
    found = []
    for role in ROLES:
        for plugin in config_load.plugin_names(role):
            model = _params_model(role, plugin, config_load.load_plugin(role, plugin))
            for key, annotation in _walk(model, ()):
                kind = _kind(annotation)
                if kind is not None:
                    found.append(NumericField(role, plugin, key, *kind))
    return found


@pytest.fixture(scope="module")
def fast_registry() -> Iterator[None]:
    """The registry's look-ups cached for this module (each reads every distribution's
    entry points, about 60 ms, and the property test validates thousands of configs)."""
    patch = pytest.MonkeyPatch()
    patch.setattr(config_load, "plugin_names", functools.cache(registry.plugin_names))
    patch.setattr(config_load, "load_plugin", functools.cache(registry.load_plugin))
    yield
    patch.undo()


@functools.cache
def _fields() -> tuple[NumericField, ...]:
    return tuple(numeric_fields())


def validate(field: NumericField, value: float) -> str | None:
    """None when the config is accepted; else the ConfigError's text, checked to name the key
    and its line."""
    reader = config_load._Reader(field.toml(value), "case.toml", Path.cwd())
    try:  # the role's table alone (parse_config would validate every role's defaults too)
        reader.component(field.role, reader.data["components"][field.role])
    except ConfigError as exc:
        text = str(exc)
        assert f"{field.dotted}:" in text or f"{field.dotted}." in text, text
        assert exc.line is not None, text
        return text
    return None


def by_role(fields: list[NumericField], per_role: int | None) -> list[list[NumericField]]:
    """The fields of each role's default plugin, ``per_role`` of them spread over its list
    (all when None), as rounds: round k holds the k-th chosen field of every role."""
    chosen = []
    for role in ROLES:
        of_role = [f for f in fields if f.role == role and f.plugin == DEFAULT_PLUGINS[role]]
        if per_role is not None:
            of_role = of_role[:: max(1, len(of_role) // per_role)][:per_role]
        chosen.append(of_role)
    rounds = max((len(c) for c in chosen), default=0)
    return [[c[k] for c in chosen if k < len(c)] for k in range(rounds)]


@pytest.fixture(scope="module")
def drives(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from slamrt.sim.dataset import write_dataset
    from slamrt.sim.scenario import load_scenario

    tmp = tmp_path_factory.mktemp("drive")
    (tmp / "w.yaml").write_text(WORLD, encoding="utf-8")
    (tmp / "s.yaml").write_text(SCENARIO, encoding="utf-8")
    scenario = load_scenario(tmp / "s.yaml")
    return {s: write_dataset(scenario, tmp / s, s)[0] for s in ("laser2d", "lidar3d")}


def run_cases(
    cases: list[tuple[str, str]], data: Path, out: Path, frames: int = FRAMES
) -> dict[str, dict]:
    """Run ``(id, toml)`` cases in one subprocess; the outcome of each by id. Fails the test
    when the process dies (a native abort) or a case raises something else than SlamrtError."""
    job = out / "job.json"
    out.mkdir(parents=True, exist_ok=True)
    body = {"data": str(data), "out": str(out), "frames": frames}
    job.write_text(json.dumps({**body, "cases": [{"id": i, "toml": t} for i, t in cases]}))
    done = subprocess.run(
        [sys.executable, str(WORKER), str(job)],
        capture_output=True,
        text=True,
        timeout=60 + 30 * len(cases),
        check=False,
    )
    records = [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
    started = [r["start"] for r in records if "start" in r]
    outcomes = {r["id"]: r for r in records if "outcome" in r}
    if done.returncode != 0:
        last = started[-1] if started else None
        pytest.fail(
            f"the worker died (rc {done.returncode}) during {last!r}: {done.stderr[-2000:]}"
        )
    crashes = {i: r["message"] for i, r in outcomes.items() if r["outcome"] == "crash"}
    assert not crashes, crashes
    assert set(outcomes) == {i for i, _ in cases}
    return outcomes


def _merge(into: dict[str, Any], table: dict[str, Any]) -> None:
    for key, value in table.items():
        if isinstance(value, dict) and isinstance(into.get(key), dict):
            _merge(into[key], value)
        else:
            into[key] = value


def _check_property(per_role: int | None, drives: dict[str, Path], tmp_path: Path) -> None:
    """Every hostile value of every field is refused naming its key, or runs: the accepted
    values of ``per_role`` fields of each role (all when None) run in rounds, one field per
    role in one config."""
    accepted: dict[NumericField, list[float]] = {}
    for field in _fields():
        values = [v for v in field.values() if validate(field, v) is None]
        if values:
            accepted[field] = values
    cases: dict[str, list[tuple[str, str]]] = {"laser2d": [], "lidar3d": []}
    rounds = by_role(list(accepted), per_role)
    if per_role is not None:  # the sample runs as one round: its fields of a role together
        rounds = [[f for r in rounds for f in r]]
    for k, round_fields in enumerate(rounds):
        for v in range(max(len(accepted[f]) for f in round_fields)):
            chosen = [(f, accepted[f][v]) for f in round_fields if v < len(accepted[f])]
            name = f"round {k}: " + ", ".join(f"{f.dotted} = {value}" for f, value in chosen)
            tables: dict[str, Any] = {}
            for f, value in chosen:
                _merge(tables, f.table(value))
            text = tomli_w.dumps({"components": tables})
            cases["laser2d"].append((name, text))
            if any(f.role in ("tracker", "map_merger") for f, _ in chosen):
                cases["lidar3d"].append((name, text))
    for sensor, batch in cases.items():
        if batch:
            outcomes = run_cases(batch, drives[sensor], tmp_path / sensor)
            for case_id, outcome in outcomes.items():
                if outcome["outcome"] == "ran":
                    assert outcome["frames"] > 0, case_id


def test_every_role_has_numeric_fields_enumerated(fast_registry: None) -> None:
    fields = _fields()
    roles = {f.role for f in fields}
    # the roles with numeric parameters in the built-in plugins
    assert {"tracker", "map_merger", "loop_detector", "relocalizer", "map_store"} <= roles
    assert any(f.dotted == "components.tracker.initial_threshold" for f in fields)
    assert any(f.in_list for f in fields)  # checks.retry_yaw_deg


@pytest.mark.parametrize(
    ("key", "literal"),
    [
        ("initial_threshold", "1e308"),
        ("initial_threshold", "inf"),
        ("voxel_size", "inf"),
        ("max_points_per_voxel", "1e23"),
        ("max_points_per_voxel", "100000000000000000000000"),
    ],
)
def test_the_reported_tracker_values_are_refused_naming_the_key(key: str, literal: str) -> None:
    with pytest.raises(ConfigError) as caught:
        parse_config(f"[components.tracker]\n{key} = {literal}\n", path="run.toml")
    assert str(caught.value).startswith(f"run.toml:2: components.tracker.{key}: ")


def test_hostile_values_of_a_sample_of_fields(
    fast_registry: None, drives: dict[str, Path], tmp_path: Path
) -> None:
    _check_property(2, drives, tmp_path)


@pytest.mark.slow
def test_hostile_values_of_every_field(
    fast_registry: None, drives: dict[str, Path], tmp_path: Path
) -> None:
    _check_property(None, drives, tmp_path)
