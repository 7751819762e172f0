"""What a simulator world is: its MJCF, bounds, named starts, movable objects and site map.

World frame: +z up, floor at z = 0, metres and radians; headings are measured counter-clockwise
from +x. Movable objects are MuJoCo mocap bodies: static for the physics (the robot cannot push
them), and moved only through ``SimWorld.move_object``. An object's z is the height of its body
origin (the ball's centre for the target, the box's centre for boxes).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from schemas.maps import ConnectivityGraph, DockSpec, Rect, SiteMap
from simulator.robot import RobotGeometry, RobotMJCF


@dataclass(frozen=True)
class Pose2D:
    x: float
    y: float
    theta: float


@dataclass(frozen=True)
class ObjectPlacement:
    name: str
    x: float
    y: float
    z: float


@dataclass(frozen=True)
class StartState:
    robot: Pose2D
    pan: float
    tilt: float
    objects: tuple[ObjectPlacement, ...] = ()


class CameraRays(Protocol):
    """What a start needs of the camera: rays through pixels, for a robot pose and turret angles.

    Pixels are relative to the image centre, x right, y down, in the simulator's image size.
    """

    @property
    def image_size(self) -> tuple[int, int]: ...

    def ray(
        self, robot: Pose2D, pan: float, tilt: float, pixel: tuple[float, float]
    ) -> tuple[np.ndarray, np.ndarray]:
        """(origin, unit direction) in the world frame."""
        ...


StartSampler = Callable[[str, np.random.Generator, CameraRays], StartState]


@dataclass(frozen=True)
class WorldSpec:
    name: str
    mjcf: str
    bounds: Rect  # the floor inside the outer walls (recesses included)
    starts: tuple[str, ...]
    default_start: str
    movable_objects: tuple[str, ...]
    sample_start: StartSampler = field(repr=False, compare=False)
    site_map: SiteMap | None = field(default=None, repr=False)

    @property
    def dock(self) -> DockSpec | None:
        return None if self.site_map is None else self.site_map.dock

    @property
    def graph(self) -> ConnectivityGraph | None:
        return None if self.site_map is None else self.site_map.graph


WorldBuilder = Callable[[RobotMJCF, RobotGeometry, float, tuple[int, int]], WorldSpec]
