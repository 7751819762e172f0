"""Site maps and the robot's description are data: the simulator's worlds are built from them and
the skills read them without the simulator."""

from __future__ import annotations

import ast
import itertools
import math
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

from schemas.maps import MAP_NAMES, SiteMap, load_site_map
from schemas.robot_description import load_robot_description
from simulator.robot import RobotGeometry, RobotLimits, build_robot_mjcf
from simulator.world import SimConfig, SimWorld
from simulator.worlds import WORLDS
from simulator.worlds.geometry import STATION_CLEARANCE

ROOT = Path(__file__).resolve().parents[1]


def _boxes(mjcf: str) -> dict[str, tuple[float, float, float, float]]:
    """(x, y, half x, half y) of every box geom of a world's MJCF, by name."""
    boxes = {}
    for geom in ET.fromstring(mjcf).iter("geom"):
        if geom.get("type") == "box" and geom.get("name"):
            x, y, _ = (float(v) for v in geom.get("pos", "0 0 0").split())
            hx, hy, _ = (float(v) for v in geom.get("size", "0 0 0").split())
            boxes[geom.get("name", "")] = (x, y, hx, hy)
    return boxes


def test_every_world_is_built_from_its_shipped_map() -> None:
    assert set(WORLDS) == set(MAP_NAMES)
    for name, build in WORLDS.items():
        spec = build(build_robot_mjcf(), RobotGeometry(), 0.002, (64, 48))
        assert spec.site_map == load_site_map(name)
        assert spec.dock == load_site_map(name).dock and spec.graph == load_site_map(name).graph


@pytest.mark.parametrize("world", ["docking", "rooms"])
def test_the_worlds_walls_have_the_maps_openings_and_its_dock(world: str) -> None:
    site_map = load_site_map(world)
    dock = site_map.dock
    assert dock is not None
    with SimWorld(SimConfig(world=world, camera_width=64, camera_height=48)) as sim:
        boxes = _boxes(sim.spec.mjcf)
        assert sim.spec.dock == dock
        for wall in site_map.walls:
            pieces = sorted((v for k, v in boxes.items() if k.rsplit("_", 1)[0] == wall.name), key=lambda b: b[:2])
            assert pieces, f"no geoms of wall {wall.name}"
            axis = 0 if wall.horizontal else 1
            fixed = wall.start[1 - axis]
            assert all(p[1 - axis] == pytest.approx(fixed) for p in pieces)
            spans = [(p[axis] - p[axis + 2], p[axis] + p[axis + 2]) for p in pieces]
            gaps = [edge for a, b in itertools.pairwise(spans) for edge in (a[1], b[0])]
            expected = []
            for opening in wall.openings:
                centre, width = site_map.opening(opening)
                expected.append((centre[axis] - width / 2.0, centre[axis] + width / 2.0))
            assert gaps == pytest.approx([edge for gap in sorted(expected) for edge in gap]), wall.name
        # The station's face is where the docked robot's bumper stops.
        sx, sy, shx, shy = boxes["dock_recess_station"]
        ux, uy = math.cos(dock.pose.theta), math.sin(dock.pose.theta)
        face = (sx - ux * shx, sy - uy * shy)
        ahead = ux * (face[0] - dock.pose.x) + uy * (face[1] - dock.pose.y)
        assert ahead == pytest.approx(sim.geometry.bumper_radius + STATION_CLEARANCE, abs=1e-9)
        sim.place_robot(dock.pose.x, dock.pose.y, dock.pose.theta)
        assert sim.is_docked()
        if site_map.graph is not None:
            for door in site_map.graph.doors():
                assert door.heading is not None
                sim.place_robot(door.x, door.y, door.heading)  # no wall in a door's opening


def test_a_map_that_contradicts_itself_is_refused() -> None:
    data = load_site_map("rooms").model_dump()
    data["walls"][0]["openings"] = ["door_nowhere"]
    with pytest.raises(ValueError, match="no opening 'door_nowhere'"):
        SiteMap.model_validate(data)
    data = load_site_map("rooms").model_dump()
    data["dock"]["pose"]["x"] += 0.1
    with pytest.raises(ValueError, match="must be the dock's pose"):
        SiteMap.model_validate(data)
    with pytest.raises(ValueError, match="shipped maps are"):
        load_site_map("moon")


def test_the_simulated_robot_is_the_described_robot() -> None:
    robot = load_robot_description()
    geometry, limits = RobotGeometry(), RobotLimits()
    for name in ("base_radius", "bumper_radius", "wheel_radius", "wheel_track", "sonar_count"):
        assert getattr(geometry, name) == getattr(robot, name), name
    for name in ("max_linear_speed", "max_angular_speed", "pan_min", "pan_max", "tilt_min", "tilt_max",
                 "max_pan_rate", "max_tilt_rate", "sonar_max_range", "camera_fovy_deg"):
        assert getattr(limits, name) == getattr(robot, name), name


def _imported_modules(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_skills_import_no_simulator_module() -> None:
    offenders = {str(path.relative_to(ROOT)): sorted(m for m in _imported_modules(path)
                                                     if m == "simulator" or m.startswith("simulator."))
                 for path in sorted((ROOT / "skills").rglob("*.py"))}
    assert {k: v for k, v in offenders.items() if v} == {}
    # At run time too: importing every skill (and the maps they read) loads no simulator module.
    modules = [f"skills.{p.stem}" for p in sorted((ROOT / "skills").glob("*.py")) if p.stem != "__init__"]
    code = (f"import importlib, sys\nfor m in {modules!r}: importlib.import_module(m)\n"
            "print(sorted(m for m in sys.modules if m == 'simulator' or m.startswith('simulator.')))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120,
                            check=False)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"
