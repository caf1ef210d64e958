"""Simulator input files: worlds and scenarios parse, and every bad input names file:line."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from slamrt.errors import ConfigError
from slamrt.sim.scenario import find_builtin, load_scenario
from slamrt.sim.world import load_world
from slamrt.sim.yamlio import load_yaml

WORLD = """\
name: box
walls:
  - rect: [0, 0, 10, 6]
  - box: [4, 2, 5, 3]
    height: 0.8
  - {polyline: [[7, 0], [7, 4]]}
places:
  a: [1, 1]
  b: {at: [9, 5], heading: 90}
  c: [2, 5]
regions:
  dark: {kind: dark, rect: [8, 0, 10, 2]}
"""


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def _scenario(tmp_path: Path, steps: str, start: str = "a") -> Path:
    _write(tmp_path, "box.yaml", WORLD)
    body = f"world: box.yaml\nstart: {start}\nsteps:\n" + textwrap.indent(
        textwrap.dedent(steps), "  "
    )
    return _write(tmp_path, "sc.yaml", body)


def _error(excinfo: pytest.ExceptionInfo, path: Path, line: int) -> str:
    err = excinfo.value
    assert err.path == str(path), str(err)
    assert err.line == line, str(err)
    assert str(err).startswith(f"{path}:{line}: ")
    return str(err)


def test_world_parses_walls_places_regions(tmp_path: Path) -> None:
    world = load_world(_write(tmp_path, "w.yaml", WORLD))
    assert len(world.a) == 4 + 4 + 1
    assert world.heights.tolist().count(0.8) == 4
    assert world.places["b"].heading == pytest.approx(1.5707963)
    assert world.inside_solid(4.5, 2.5) and not world.inside_solid(3.0, 2.5)
    assert world.dark_at(9, 1) == ["dark"] and world.dark_at(1, 1) == []
    assert world.path_clearance((1, 1), (9, 1)) == 0.0  # crosses the wall at x = 7
    assert world.path_clearance((1, 5), (9, 5)) == pytest.approx(1.0)


def test_repeat_and_offset_copy_geometry(tmp_path: Path) -> None:
    text = "walls:\n  - {box: [0, 0, 1, 1], offset: [2, 0], repeat: 3, step: [10, 0]}\n"
    world = load_world(_write(tmp_path, "w.yaml", text))
    assert len(world.solids) == 3
    assert world.inside_solid(22.5, 0.5) and not world.inside_solid(0.5, 0.5)


def test_yaml_keeps_lines(tmp_path: Path) -> None:
    data = load_yaml(_write(tmp_path, "w.yaml", WORLD))
    assert data.lines["walls"] == 2
    assert data["walls"].lines == [3, 4, 6]
    assert data["places"].lines["b"] == 9


def test_world_without_walls(tmp_path: Path) -> None:
    path = _write(tmp_path, "w.yaml", "name: empty\nwalls: []\nplaces: {a: [0, 0]}\n")
    with pytest.raises(ConfigError) as e:
        load_world(path)
    assert "needs walls" in _error(e, path, 2)
    path = _write(tmp_path, "w2.yaml", "name: empty\nplaces: {a: [0, 0]}\n")
    with pytest.raises(ConfigError) as e:
        load_world(path)
    assert "needs walls" in str(e.value)


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [
        ("walls:\n  - rect: [0, 0, 1]\n", 2, "rect must be"),
        ("walls:\n  - {rect: [0, 0, 1, 1]}\n  - {circle: 3}\n", 3, "unknown key 'circle'"),
        ("walls:\n  - {polyline: [[0, 0], [0, 0]]}\n", 2, "zero-length"),
        (
            "walls:\n  - rect: [0, 0, 5, 5]\nregions:\n  r: {kind: cave, rect: [0, 0, 1, 1]}\n",
            4,
            "region kind",
        ),  # fmt: skip
        ("walls:\n  - rect: [0, 0, 5, 5]\nplaces:\n  p: [0, 2]\n", 4, "inside a wall"),
        ("walls:\n  - rect: [0, 0, 5, 5\n", 3, "YAML syntax"),
    ],
)
def test_bad_world(tmp_path: Path, text: str, line: int, words: str) -> None:
    path = _write(tmp_path, "w.yaml", text)
    with pytest.raises(ConfigError) as e:
        load_world(path)
    assert words in _error(e, path, line)


def test_scenario_parses(tmp_path: Path) -> None:
    path = _scenario(tmp_path, "- label: go\n  path: [c, [3, 5], b]\n")
    sc = load_scenario(path)
    assert [t.name for t in sc.steps[0].path] == ["c", None, "b"]
    assert sc.steps[0].line == 4


def test_scenario_unknown_place(tmp_path: Path) -> None:
    path = _scenario(tmp_path, "- label: go\n  path:\n    - c\n    - kitchen\n")
    with pytest.raises(ConfigError) as e:
        load_scenario(path)
    msg = _error(e, path, 7)
    assert "unknown place 'kitchen'" in msg and "a, b, c" in msg


def test_scenario_path_through_a_wall(tmp_path: Path) -> None:
    path = _scenario(tmp_path, "- label: go\n  path: [c,\n         b]\n- label: x\n  path: [a]\n")
    # c (2, 5) -> b (9, 5) is clear; b -> a crosses the wall at x = 7
    with pytest.raises(ConfigError) as e:
        load_scenario(path)
    assert "crosses a wall" in _error(e, path, 8)


def test_scenario_path_too_close_to_a_wall(tmp_path: Path) -> None:
    # c (2, 5) -> (9, 3.8) grazes the end of the wall x = 7, y in [0, 4]
    path = _scenario(tmp_path, "- label: go\n  path: [[9, 3.8]]\n", start="c")
    with pytest.raises(ConfigError) as e:
        load_scenario(path)
    assert "passes 0.14 m from a wall (the robot's radius is 0.17 m)" in _error(e, path, 5)


def test_kidnap_into_a_wall(tmp_path: Path) -> None:
    path = _scenario(tmp_path, "- label: k\n  kidnap: [4.5, 2.5]\n")
    with pytest.raises(ConfigError) as e:
        load_scenario(path)
    assert "kidnap target (4.5, 2.5) is inside a wall" in _error(e, path, 5)
    path = _scenario(tmp_path, "- label: k\n  kidnap: [6.9, 3]\n")
    with pytest.raises(ConfigError) as e:
        load_scenario(path)
    msg = _error(e, path, 5)
    assert "(6.9, 3) is too close to a wall (0.10 m from one; the robot's radius is 0.17 m)" in msg


def test_scenario_other_errors(tmp_path: Path) -> None:
    path = _scenario(tmp_path, "- label: k\n  sensor_failure: {region: attic}\n")
    with pytest.raises(ConfigError) as e:
        load_scenario(path)
    assert "unknown region 'attic'" in _error(e, path, 5)
    path = _scenario(tmp_path, "- label: k\n  teleport: b\n")
    with pytest.raises(ConfigError) as e:
        load_scenario(path)
    assert "unknown key 'teleport'" in _error(e, path, 5)
    with pytest.raises(ConfigError, match="no built-in scenario named 'nope'"):
        load_scenario("nope")


def test_builtin_scenarios_load() -> None:
    case = load_scenario("case_study")
    assert len(case.steps) == 15
    assert case.steps[10].kidnap is not None and case.steps[13].power_off
    assert case.steps[14].power_on is not None
    kidnap = load_scenario("kidnap")
    assert sum(s.kidnap is not None for s in kidnap.steps) == 2


def _furniture(world, x0: float, x1: float, y0: float, y1: float, dx: float = 0.0) -> set:
    """The wall segments whose midpoints lie strictly inside the rectangle, moved by ``dx``."""
    out = set()
    for a, b in zip(world.a, world.b, strict=True):
        mid = (a + b) / 2
        if x0 < mid[0] < x1 and y0 < mid[1] < y1:
            ends = [(round(p[0] + dx, 6), round(p[1], 6)) for p in (a, b)]
            out.add(tuple(sorted(ends)))
    return out


def test_aliased_building_repeats_w1_in_e1_and_nothing_else() -> None:
    """The stress-test world is the Fig. 10 building with W1's furniture, moved 20 m east, in
    E1 (its header's claim); every other wall is the building's, and the scenario is
    kidnap.yaml's in that world (the two copies cannot drift apart unnoticed). The pillars
    along the hallway's south wall stand at y 8.7-9, on the rooms' side: left out as y > 8.5."""
    plain = load_world(find_builtin("building", "world"))
    aliased = load_world(find_builtin("building_aliased", "world"))
    w1 = _furniture(aliased, 0, 10, 0, 8.5, dx=20.0)
    assert w1 and _furniture(aliased, 20, 30, 0, 8.5) == w1
    assert _furniture(plain, 20, 30, 0, 8.5) != w1
    outside = _furniture(aliased, -1, 31, -1, 21) - _furniture(aliased, 20, 30, 0, 8.5)
    assert outside == _furniture(plain, -1, 31, -1, 21) - _furniture(plain, 20, 30, 0, 8.5)
    scenario, plain_scenario = load_scenario("kidnap_aliased"), load_scenario("kidnap")
    assert scenario.world.name == "building_aliased"
    # the story is kidnap.yaml's, step for step, robot and sensors too: only the world differs
    assert scenario.steps == plain_scenario.steps
    assert (scenario.robot, scenario.laser2d, scenario.odometry, scenario.seed) == (
        plain_scenario.robot,
        plain_scenario.laser2d,
        plain_scenario.odometry,
        plain_scenario.seed,
    )
    drop = [s.kidnap for s in scenario.steps if s.kidnap is not None][-1]
    assert 20 < drop.x < 30 and 0 < drop.y < 9  # the second drop is in E1
