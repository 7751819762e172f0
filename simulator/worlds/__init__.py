"""The simulator's worlds, one module each, built from the shipped site maps (``schemas.maps``).

* ``visual_target``: an 8 x 8 m room with a red ball on a pole (watch, orientation, approach).
* ``docking``: a 6 x 6 m room with a docking station in a recess of its north wall.
* ``rooms``: four rooms, an L-shaped corridor and a dock, with the connectivity graph of Fig. 7
  of Kaiser & Dillmann 1997.

Each world module says its named starts; the first of each world is its default and is
randomised by the seed (the others are fixed, the seed then only changes the odometry's errors
and the sonar noise). ``geometry`` turns a map's walls and dock into boxes, ``mjcf`` writes the
document, ``spec`` holds the types, ``starts`` the start helpers.
"""

from __future__ import annotations

from schemas.maps import ConnectivityGraph, DockSpec, EdgeSkill, PlaceKind, Rect
from simulator.worlds.docking import STARTS as DOCKING_STARTS
from simulator.worlds.docking import build_docking
from simulator.worlds.geometry import WALL_HEIGHT, WALL_THICKNESS
from simulator.worlds.rooms import STARTS as ROOMS_STARTS
from simulator.worlds.rooms import build_rooms
from simulator.worlds.spec import CameraRays, ObjectPlacement, Pose2D, StartState, WorldBuilder, WorldSpec
from simulator.worlds.visual_target import STARTS as VISUAL_TARGET_STARTS
from simulator.worlds.visual_target import build_visual_target

WORLD_STARTS: dict[str, tuple[str, ...]] = {
    "visual_target": VISUAL_TARGET_STARTS,
    "docking": DOCKING_STARTS,
    "rooms": ROOMS_STARTS,
}

WORLDS: dict[str, WorldBuilder] = {
    "visual_target": build_visual_target,
    "docking": build_docking,
    "rooms": build_rooms,
}

__all__ = [
    "WALL_HEIGHT",
    "WALL_THICKNESS",
    "WORLDS",
    "WORLD_STARTS",
    "CameraRays",
    "ConnectivityGraph",
    "DockSpec",
    "EdgeSkill",
    "ObjectPlacement",
    "PlaceKind",
    "Pose2D",
    "Rect",
    "StartState",
    "WorldBuilder",
    "WorldSpec",
]
