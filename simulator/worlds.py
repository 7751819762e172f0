"""The simulator's worlds: geometry as MJCF, named starts, the dock and the rooms' connectivity graph.

World frame: +z up, floor at z = 0, metres and radians; headings are measured counter-clockwise
from +x. Every world is an axis-aligned layout of 2 m high, 0.1 m thick walls.

* ``visual_target``: an 8 x 8 m room centred on the origin with a saturated red ball on a grey
  pole (the only red thing in any world), for the watch / orientation / approach skills.
* ``docking``: a 6 x 6 m room whose north wall has a recess with a docking station at its back.
* ``rooms``: four rooms and an L-shaped corridor joined by doors of different widths, a corridor
  turn, and a dock in a recess, with the connectivity graph of Fig. 7 of Kaiser & Dillmann 1997.

Named starts (the first of each world is its default and is randomised by the seed; the others
are fixed, the seed then only changes the odometry's errors and the sonar noise):

* visual_target ``random``: robot pose, turret angles and target drawn so that the target is
  inside the image (within 80 % of the half-width and half-height from the centre);
  ``random_anywhere``: target anywhere in the room, seen or not. ``paper``: the watch experiment, robot at (-2, 0, 0) with pan
  and tilt 0 and the target at (243 W/640, 82 H/480) px from the centre of a W x H image, 3 m
  away in plan. ``orientation``: turret pan +0.61 rad (turret left of the body), body heading
  -0.61 rad, so body heading minus turret heading is -0.61 rad, with the target centred in the
  image. ``approach``: robot at (0, 0, 0), turret straight, target at (3.0, 0.9), 0.75 m high.
* docking ``random``: 1.0-2.2 m in front of the recess, +-0.8 m to the side, heading within
  0.6 rad of facing it; ``front``: 1.5 m in front, facing it; ``docked``: at the docked pose.
* rooms ``random``: anywhere in a room or the corridor; ``corridor``: west end of the south
  corridor facing east; ``dock_front``: 1.5 m in front of the dock, facing it.

Movable objects are MuJoCo mocap bodies: static for the physics (the robot cannot push them), and
moved only through ``SimWorld.move_object``. An object's z is the height of its body origin (the
ball's centre for the target, the box's centre for boxes).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import Protocol

import numpy as np

from simulator.robot import (
    WORLD_CONAFFINITY,
    WORLD_CONTYPE,
    RobotGeometry,
    RobotMJCF,
)

WALL_HEIGHT = 2.0
WALL_THICKNESS = 0.1
TARGET_RADIUS = 0.10
TARGET_RGBA = (1.0, 0.0, 0.0, 1.0)
# Paper's watch experiment (2002, Section 7): target at (243, 82) px from the centre of 640x480.
PAPER_PIXEL_640x480 = (243.0, 82.0)
PAPER_IMAGE_SIZE = (640, 480)
ORIENTATION_BODY_TO_TURRET = -0.61  # body heading minus turret heading at the orientation start

# Named starts, described in the module docstring; the first is each world's default.
VISUAL_TARGET_STARTS = ("random", "random_anywhere", "paper", "orientation", "approach")
DOCKING_STARTS = ("random", "front", "docked")
ROOMS_STARTS = ("random", "corridor", "dock_front")


@dataclass(frozen=True)
class Pose2D:
    x: float
    y: float
    theta: float


@dataclass(frozen=True)
class Rect:
    x_min: float
    x_max: float
    y_min: float
    y_max: float

    @property
    def centre(self) -> tuple[float, float]:
        return ((self.x_min + self.x_max) / 2.0, (self.y_min + self.y_max) / 2.0)

    @property
    def width(self) -> float:
        return self.x_max - self.x_min

    @property
    def height(self) -> float:
        return self.y_max - self.y_min

    def contains(self, x: float, y: float) -> bool:
        return self.x_min <= x <= self.x_max and self.y_min <= y <= self.y_max

    def shrunk(self, margin: float) -> Rect:
        return Rect(self.x_min + margin, self.x_max - margin, self.y_min + margin, self.y_max - margin)


def wrap_angle(angle: float) -> float:
    """Angle in [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class DockSpec:
    """The docking station and the region the robot must reach to count as docked.

    ``pose`` is where the robot's base frame is when docked: its centre 1 cm short of the station,
    facing the station (heading ``pose.theta``). ``mouth`` is the centre of the recess opening.
    """

    pose: Pose2D
    mouth: tuple[float, float]
    recess_width: float
    recess_depth: float
    along_tolerance: float = 0.05  # m, along the recess axis
    lateral_tolerance: float = 0.05  # m, across it
    heading_tolerance: float = 0.12  # rad

    def is_docked(self, pose: Pose2D) -> bool:
        c, s = math.cos(self.pose.theta), math.sin(self.pose.theta)
        dx, dy = pose.x - self.pose.x, pose.y - self.pose.y
        along = c * dx + s * dy
        lateral = -s * dx + c * dy
        heading_error = wrap_angle(pose.theta - self.pose.theta)
        return (
            abs(along) <= self.along_tolerance
            and abs(lateral) <= self.lateral_tolerance
            and abs(heading_error) <= self.heading_tolerance
        )


class PlaceKind(str, Enum):
    ROOM = "room"
    CORRIDOR = "corridor"
    CORNER = "corner"
    DOOR = "door"
    DOCK = "dock"


class EdgeSkill(str, Enum):
    """Elementary action skill that takes the robot along an edge (Fig. 7, 1997 paper)."""

    DOOR_PASSING = "door_passing"
    DOCKING = "docking"
    TURN = "turn"


@dataclass(frozen=True)
class Place:
    """A node of the connectivity graph.

    ``x, y``: the place's reference point (room centre, door centre, docked pose).
    ``area``: floor area of rooms, corridors and corners.
    ``width``: free opening of a door (m).
    ``heading``: for a door, the direction of passage (either way along it); for the dock, the
    robot's heading when docked.
    """

    name: str
    kind: PlaceKind
    x: float
    y: float
    area: Rect | None = None
    width: float | None = None
    heading: float | None = None


@dataclass(frozen=True)
class Edge:
    a: str
    b: str
    skill: EdgeSkill


@dataclass(frozen=True)
class ConnectivityGraph:
    """Undirected graph of places; each edge names the skill that traverses it."""

    places: tuple[Place, ...]
    edges: tuple[Edge, ...]

    def __post_init__(self) -> None:
        names = [p.name for p in self.places]
        if len(set(names)) != len(names):
            raise ValueError(f"places: duplicate place names in {names}")
        known = set(names)
        for edge in self.edges:
            for end in (edge.a, edge.b):
                if end not in known:
                    raise ValueError(f"edges: edge {edge} names unknown place {end!r}")

    def place(self, name: str) -> Place:
        for p in self.places:
            if p.name == name:
                return p
        raise ValueError(f"name: no place {name!r}; places are {[p.name for p in self.places]}")

    def neighbours(self, name: str) -> tuple[tuple[str, EdgeSkill], ...]:
        self.place(name)
        out: list[tuple[str, EdgeSkill]] = []
        for e in self.edges:
            if e.a == name:
                out.append((e.b, e.skill))
            elif e.b == name:
                out.append((e.a, e.skill))
        return tuple(out)

    def doors(self) -> tuple[Place, ...]:
        return tuple(p for p in self.places if p.kind is PlaceKind.DOOR)

    def shortest_path(self, start: str, goal: str) -> tuple[str, ...] | None:
        """Fewest-edges path from start to goal, or None when they are not connected."""
        self.place(start)
        self.place(goal)
        previous: dict[str, str | None] = {start: None}
        queue = deque([start])
        while queue:
            current = queue.popleft()
            if current == goal:
                path = [current]
                while (before := previous[path[-1]]) is not None:
                    path.append(before)
                return tuple(reversed(path))
            for nxt, _ in self.neighbours(current):
                if nxt not in previous:
                    previous[nxt] = current
                    queue.append(nxt)
        return None

    def is_connected(self) -> bool:
        if not self.places:
            return True
        first = self.places[0].name
        return all(self.shortest_path(first, p.name) is not None for p in self.places)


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
    dock: DockSpec | None = None
    graph: ConnectivityGraph | None = None


# ---------------------------------------------------------------- MJCF pieces


def _f(value: float) -> str:
    return f"{value:.9g}"


def _vec(*values: float) -> str:
    return " ".join(_f(v) for v in values)


@dataclass(frozen=True)
class _Box:
    name: str
    x: float
    y: float
    z: float
    hx: float
    hy: float
    hz: float
    material: str


def _box_xml(box: _Box) -> str:
    return (
        f'<geom name="{box.name}" class="world" type="box" material="{box.material}" '
        f'pos="{_vec(box.x, box.y, box.z)}" size="{_vec(box.hx, box.hy, box.hz)}"/>'
    )


def _wall(
    name: str,
    start: tuple[float, float],
    end: tuple[float, float],
    gaps: Sequence[tuple[float, float]] = (),
) -> list[_Box]:
    """An axis-aligned wall on the line start-end, with openings (centre along the line, width).

    The wall overhangs its end points by half a thickness so that walls meeting at a corner close it.
    """
    (x0, y0), (x1, y1) = start, end
    if x0 != x1 and y0 != y1:
        raise ValueError(f"{name}: walls must be axis-aligned, got {start} -> {end}")
    horizontal = y0 == y1
    lo, hi = (min(x0, x1), max(x0, x1)) if horizontal else (min(y0, y1), max(y0, y1))
    fixed = y0 if horizontal else x0
    half = WALL_THICKNESS / 2.0
    cuts = sorted((c - w / 2.0, c + w / 2.0) for c, w in gaps)
    pieces: list[tuple[float, float]] = []
    cursor = lo - half
    for a, b in cuts:
        if not (lo < a < b < hi):
            raise ValueError(f"{name}: opening {a:.3f}..{b:.3f} does not fit in {lo}..{hi}")
        pieces.append((cursor, a))
        cursor = b
    pieces.append((cursor, hi + half))
    boxes = []
    for i, (a, b) in enumerate(pieces):
        centre, length = (a + b) / 2.0, (b - a) / 2.0
        if horizontal:
            boxes.append(_Box(f"{name}_{i}", centre, fixed, WALL_HEIGHT / 2, length, half, WALL_HEIGHT / 2, "wall"))
        else:
            boxes.append(_Box(f"{name}_{i}", fixed, centre, WALL_HEIGHT / 2, half, length, WALL_HEIGHT / 2, "wall"))
    return boxes


def _recess(
    name: str,
    mouth: tuple[float, float],
    into: tuple[int, int],
    width: float,
    depth: float,
    robot: RobotGeometry,
) -> tuple[list[_Box], DockSpec]:
    """A pocket behind a wall opening (the opening is cut by the caller), a station at its back.

    ``into`` is the axis-aligned unit direction from the room into the pocket.
    """
    ux, uy = into
    lx, ly = -uy, ux  # lateral direction
    mx, my = mouth
    half = WALL_THICKNESS / 2.0
    boxes: list[_Box] = []
    for side, sign in (("a", 1.0), ("b", -1.0)):
        offset = sign * (width / 2.0 + half)
        cx = mx + lx * offset + ux * depth / 2.0
        cy = my + ly * offset + uy * depth / 2.0
        hx = abs(ux) * (depth / 2.0 + half) + abs(lx) * half
        hy = abs(uy) * (depth / 2.0 + half) + abs(ly) * half
        boxes.append(_Box(f"{name}_side_{side}", cx, cy, WALL_HEIGHT / 2, hx, hy, WALL_HEIGHT / 2, "wall"))
    back = depth + half
    span = width / 2.0 + WALL_THICKNESS
    boxes.append(
        _Box(
            f"{name}_back",
            mx + ux * back,
            my + uy * back,
            WALL_HEIGHT / 2,
            abs(ux) * half + abs(lx) * span,
            abs(uy) * half + abs(ly) * span,
            WALL_HEIGHT / 2,
            "wall",
        )
    )
    station_depth = 0.12
    station_centre = depth - station_depth / 2.0
    station_half_width = width / 2.0 - 0.05
    boxes.append(
        _Box(
            f"{name}_station",
            mx + ux * station_centre,
            my + uy * station_centre,
            0.25,
            abs(ux) * station_depth / 2.0 + abs(lx) * station_half_width,
            abs(uy) * station_depth / 2.0 + abs(ly) * station_half_width,
            0.25,
            "dock",
        )
    )
    docked_along = depth - station_depth - robot.bumper_radius - 0.01
    dock = DockSpec(
        pose=Pose2D(mx + ux * docked_along, my + uy * docked_along, math.atan2(uy, ux)),
        mouth=mouth,
        recess_width=width,
        recess_depth=depth,
    )
    return boxes, dock


@dataclass(frozen=True)
class _MovableObject:
    name: str
    xml: str  # the mocap body, at its default position


def _target_object(x: float, y: float, z: float) -> _MovableObject:
    # The pole runs 2 m down from the ball; mocap bodies do not collide with the floor, so the
    # part below ground is simply hidden by it.
    r, g, b, a = TARGET_RGBA
    xml = f"""
    <body name="target" mocap="true" pos="{_vec(x, y, z)}">
      <geom name="target_ball" class="world" type="sphere" size="{_f(TARGET_RADIUS)}"
            rgba="{_vec(r, g, b, a)}"/>
      <geom name="target_pole" class="world" type="cylinder" size="0.015 1.0" pos="0 0 -1.0"
            material="pole"/>
    </body>"""
    return _MovableObject("target", xml)


def _box_object(name: str, x: float, y: float, half: tuple[float, float, float]) -> _MovableObject:
    xml = f"""
    <body name="{name}" mocap="true" pos="{_vec(x, y, half[2])}">
      <geom name="{name}_geom" class="world" type="box" size="{_vec(*half)}" material="crate"/>
    </body>"""
    return _MovableObject(name, xml)


def _document(
    name: str,
    robot: RobotMJCF,
    bounds: Rect,
    boxes: Sequence[_Box],
    objects: Sequence[_MovableObject],
    timestep: float,
    camera_size: tuple[int, int],
) -> str:
    cx, cy = bounds.centre
    # Orthographic fovy is a length: the square overhead image covers the larger side plus a border.
    overhead_span = max(bounds.width, bounds.height) + 0.6
    floor_half = max(bounds.width, bounds.height) / 2.0 + 1.0
    width, height = camera_size
    geoms = "\n    ".join(_box_xml(b) for b in boxes)
    bodies = "".join(o.xml for o in objects)
    return f"""<mujoco model="{name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{_f(timestep)}" integrator="implicitfast"/>
  <visual>
    <global offwidth="{width}" offheight="{height}"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.35 0.35 0.35" specular="0 0 0"/>
    <map znear="0.005"/>
  </visual>
  <asset>
    <texture name="floor_checker" type="2d" builtin="checker" width="64" height="64"
             rgb1="0.52 0.52 0.52" rgb2="0.46 0.46 0.46"/>
    <material name="floor" texture="floor_checker" texrepeat="1 1" texuniform="true" specular="0"/>
    <material name="wall" rgba="0.78 0.78 0.76 1" specular="0"/>
    <material name="pole" rgba="0.6 0.6 0.62 1" specular="0"/>
    <material name="dock" rgba="0.15 0.3 0.75 1" specular="0"/>
    <material name="crate" rgba="0.2 0.55 0.3 1" specular="0"/>
  </asset>
  <default>
    <default class="world">
      <geom contype="{WORLD_CONTYPE}" conaffinity="{WORLD_CONAFFINITY}" condim="3" friction="1 0.005 0.0001"/>
    </default>{robot.default}
  </default>
  <worldbody>
    <light name="sun" directional="true" pos="{_vec(cx, cy, 6)}" dir="0.2 0.3 -1"
           diffuse="0.55 0.55 0.55" specular="0 0 0" castshadow="false"/>
    <camera name="topdown" pos="{_vec(cx, cy, 12)}" projection="orthographic" fovy="{_f(overhead_span)}"/>
    <geom name="floor" class="world" type="plane" material="floor"
          pos="{_vec(cx, cy, 0)}" size="{_vec(floor_half, floor_half, 0.1)}"/>
    {geoms}{bodies}{robot.worldbody}
  </worldbody>
  <actuator>{robot.actuator}
  </actuator>
  <sensor>{robot.sensor}
  </sensor>
</mujoco>
"""


# ---------------------------------------------------------------- start helpers


def _robot_clear_of(
    x: float, y: float, objects: Sequence[ObjectPlacement], clearance: float
) -> bool:
    return all(math.hypot(x - o.x, y - o.y) >= clearance for o in objects)


def _place_along_ray(
    camera: CameraRays, robot: Pose2D, pan: float, tilt: float, pixel: tuple[float, float], ground_range: float
) -> tuple[float, float, float]:
    """The point on the ray through ``pixel`` that lies ``ground_range`` from the camera in plan view."""
    origin, direction = camera.ray(robot, pan, tilt, pixel)
    horizontal = math.hypot(direction[0], direction[1])
    distance = ground_range / horizontal
    point = origin + distance * direction
    return float(point[0]), float(point[1]), float(point[2])


def _scaled_paper_pixel(image_size: tuple[int, int]) -> tuple[float, float]:
    width, height = image_size
    return (
        PAPER_PIXEL_640x480[0] * width / PAPER_IMAGE_SIZE[0],
        PAPER_PIXEL_640x480[1] * height / PAPER_IMAGE_SIZE[1],
    )


_MAX_SAMPLING_ATTEMPTS = 1000


def _sampling_failed(world: str, start: str) -> RuntimeError:
    return RuntimeError(
        f"world {world!r}, start {start!r}: no valid start found in {_MAX_SAMPLING_ATTEMPTS} "
        "attempts; the world's free space is too small for its sampling limits"
    )


# ---------------------------------------------------------------- visual_target


def build_visual_target(
    robot: RobotMJCF, geometry: RobotGeometry, timestep: float, camera_size: tuple[int, int]
) -> WorldSpec:
    half = 4.0
    inner = Rect(-half + WALL_THICKNESS / 2, half - WALL_THICKNESS / 2, -half + WALL_THICKNESS / 2, half - WALL_THICKNESS / 2)
    boxes = (
        _wall("wall_south", (-half, -half), (half, -half))
        + _wall("wall_north", (-half, half), (half, half))
        + _wall("wall_west", (-half, -half), (-half, half))
        + _wall("wall_east", (half, -half), (half, half))
    )
    target_height_range = (0.25, 1.6)
    robot_margin = geometry.bumper_radius + 0.35
    target_margin = 0.4

    def sample(start: str, rng: np.random.Generator, camera: CameraRays) -> StartState:
        if start == "paper":
            robot_pose = Pose2D(-2.0, 0.0, 0.0)
            x, y, z = _place_along_ray(camera, robot_pose, 0.0, 0.0, _scaled_paper_pixel(camera.image_size), 3.0)
            return StartState(robot_pose, 0.0, 0.0, (ObjectPlacement("target", x, y, z),))
        if start == "orientation":
            pan = -ORIENTATION_BODY_TO_TURRET
            robot_pose = Pose2D(-2.0, 1.0, ORIENTATION_BODY_TO_TURRET)
            x, y, z = _place_along_ray(camera, robot_pose, pan, 0.0, (0.0, 0.0), 3.0)
            return StartState(robot_pose, pan, 0.0, (ObjectPlacement("target", x, y, z),))
        if start == "approach":
            return StartState(Pose2D(0.0, 0.0, 0.0), 0.0, 0.0, (ObjectPlacement("target", 3.0, 0.9, 0.75),))
        robot_area = inner.shrunk(robot_margin)
        target_area = inner.shrunk(target_margin)
        width, height = camera.image_size
        for _ in range(_MAX_SAMPLING_ATTEMPTS):
            robot_pose = Pose2D(
                float(rng.uniform(robot_area.x_min, robot_area.x_max)),
                float(rng.uniform(robot_area.y_min, robot_area.y_max)),
                float(rng.uniform(-math.pi, math.pi)),
            )
            pan = float(rng.uniform(-1.5, 1.5))
            tilt = float(rng.uniform(-0.3, 0.3))
            if start == "random":
                pixel = (
                    float(rng.uniform(-0.4, 0.4) * width),
                    float(rng.uniform(-0.4, 0.4) * height),
                )
                x, y, z = _place_along_ray(camera, robot_pose, pan, tilt, pixel, float(rng.uniform(1.2, 4.5)))
            else:
                x = float(rng.uniform(target_area.x_min, target_area.x_max))
                y = float(rng.uniform(target_area.y_min, target_area.y_max))
                z = float(rng.uniform(*target_height_range))
            target = ObjectPlacement("target", x, y, z)
            if (
                target_area.contains(x, y)
                and target_height_range[0] <= z <= target_height_range[1]
                and _robot_clear_of(robot_pose.x, robot_pose.y, (target,), 1.0)
            ):
                return StartState(robot_pose, pan, tilt, (target,))
        raise _sampling_failed("visual_target", start)

    return WorldSpec(
        name="visual_target",
        mjcf=_document(
            "visual_target", robot, Rect(-half, half, -half, half), boxes,
            [_target_object(2.0, 0.0, 0.8)], timestep, camera_size,
        ),
        bounds=inner,
        starts=VISUAL_TARGET_STARTS,
        default_start="random",
        movable_objects=("target",),
        sample_start=sample,
    )


# ---------------------------------------------------------------- docking


def build_docking(
    robot: RobotMJCF, geometry: RobotGeometry, timestep: float, camera_size: tuple[int, int]
) -> WorldSpec:
    half = 3.0
    recess_width, recess_depth = 0.80, 0.75
    recess_boxes, dock = _recess("dock_recess", (0.0, half), (0, 1), recess_width, recess_depth, geometry)
    boxes = (
        _wall("wall_south", (-half, -half), (half, -half))
        + _wall("wall_north", (-half, half), (half, half), gaps=[(0.0, recess_width)])
        + _wall("wall_west", (-half, -half), (-half, half))
        + _wall("wall_east", (half, -half), (half, half))
        + recess_boxes
    )
    inner = Rect(-half + WALL_THICKNESS / 2, half - WALL_THICKNESS / 2, -half + WALL_THICKNESS / 2, half + recess_depth)
    crate = _box_object("crate", -2.2, -2.2, (0.2, 0.2, 0.3))
    crate_default = ObjectPlacement("crate", -2.2, -2.2, 0.3)

    def sample(start: str, rng: np.random.Generator, camera: CameraRays) -> StartState:
        facing = dock.pose.theta
        mx, my = dock.mouth
        ux, uy = math.cos(facing), math.sin(facing)
        if start == "docked":
            return StartState(dock.pose, 0.0, 0.0, (crate_default,))
        if start == "front":
            return StartState(Pose2D(mx - 1.5 * ux, my - 1.5 * uy, facing), 0.0, 0.0, (crate_default,))
        distance = float(rng.uniform(1.0, 2.2))
        lateral = float(rng.uniform(-0.8, 0.8))
        heading = wrap_angle(facing + float(rng.uniform(-0.6, 0.6)))
        pose = Pose2D(mx - distance * ux - lateral * uy, my - distance * uy + lateral * ux, heading)
        return StartState(pose, 0.0, 0.0, (crate_default,))

    return WorldSpec(
        name="docking",
        mjcf=_document(
            "docking", robot, Rect(-half, half, -half, half + recess_depth), boxes, [crate],
            timestep, camera_size,
        ),
        bounds=inner,
        starts=DOCKING_STARTS,
        default_start="random",
        movable_objects=("crate",),
        sample_start=sample,
        dock=dock,
    )


# ---------------------------------------------------------------- rooms


def build_rooms(
    robot: RobotMJCF, geometry: RobotGeometry, timestep: float, camera_size: tuple[int, int]
) -> WorldSpec:
    # Laid out on a 12 x 10 m plan with its south-west corner at (0, 0), then centred on the origin.
    ox, oy = 6.0, 5.0

    def p(x: float, y: float) -> tuple[float, float]:
        return (x - ox, y - oy)

    def area(x0: float, x1: float, y0: float, y1: float) -> Rect:
        a, b = p(x0, y0), p(x1, y1)
        t = WALL_THICKNESS / 2
        return Rect(a[0] + t, b[0] - t, a[1] + t, b[1] - t)

    # Door free widths differ so that a fast, straight pass suits the wide doors and only a
    # careful, centred pass gets the robot (0.54 m across its bumper) through the narrow ones.
    doors = {
        "door_r1_corridor": (p(2.5, 2.0), 0.80, math.pi / 2),
        "door_r2_corridor": (p(7.5, 2.0), 1.20, math.pi / 2),
        "door_r2_east": (p(10.0, 4.0), 1.00, 0.0),
        "door_r3_east": (p(10.0, 8.0), 0.90, 0.0),
        "door_r3_r4": (p(5.0, 8.0), 0.70, 0.0),
        "door_r1_r4": (p(2.5, 6.0), 1.50, math.pi / 2),
    }

    def gap(door: str, along_x: bool) -> tuple[float, float]:
        (x, y), width, _ = doors[door]
        return (x if along_x else y, width)

    recess_width, recess_depth = 0.80, 0.75
    recess_boxes, dock = _recess("dock_recess", p(0.0, 8.0), (-1, 0), recess_width, recess_depth, geometry)
    boxes = (
        _wall("outer_south", p(0, 0), p(12, 0))
        + _wall("outer_north", p(0, 10), p(12, 10))
        + _wall("outer_east", p(12, 0), p(12, 10))
        + _wall("outer_west", p(0, 0), p(0, 10), gaps=[(p(0, 8.0)[1], recess_width)])
        + _wall("corridor_north", p(0, 2), p(10, 2),
                gaps=[gap("door_r1_corridor", True), gap("door_r2_corridor", True)])
        + _wall("corridor_west", p(10, 2), p(10, 10),
                gaps=[gap("door_r2_east", False), gap("door_r3_east", False)])
        + _wall("middle_south", p(5, 2), p(5, 6))
        + _wall("middle_north", p(5, 6), p(5, 10), gaps=[gap("door_r3_r4", False)])
        + _wall("cross_west", p(0, 6), p(5, 6), gaps=[gap("door_r1_r4", True)])
        + _wall("cross_east", p(5, 6), p(10, 6))
        + recess_boxes
    )
    areas = {
        "room_1": (PlaceKind.ROOM, area(0, 5, 2, 6)),
        "room_2": (PlaceKind.ROOM, area(5, 10, 2, 6)),
        "room_3": (PlaceKind.ROOM, area(5, 10, 6, 10)),
        "room_4": (PlaceKind.ROOM, area(0, 5, 6, 10)),
        "corridor_south": (PlaceKind.CORRIDOR, area(0, 10, 0, 2)),
        "corridor_east": (PlaceKind.CORRIDOR, area(10, 12, 2, 10)),
        "corridor_corner": (PlaceKind.CORNER, area(10, 12, 0, 2)),
    }
    places = [Place(n, kind, *rect.centre, area=rect) for n, (kind, rect) in areas.items()]
    places += [
        Place(n, PlaceKind.DOOR, x, y, width=w, heading=h) for n, ((x, y), w, h) in doors.items()
    ]
    places.append(Place("dock", PlaceKind.DOCK, dock.pose.x, dock.pose.y, heading=dock.pose.theta))
    door_sides = {
        "door_r1_corridor": ("room_1", "corridor_south"),
        "door_r2_corridor": ("room_2", "corridor_south"),
        "door_r2_east": ("room_2", "corridor_east"),
        "door_r3_east": ("room_3", "corridor_east"),
        "door_r3_r4": ("room_3", "room_4"),
        "door_r1_r4": ("room_1", "room_4"),
    }
    edges = [Edge(side, door, EdgeSkill.DOOR_PASSING) for door, sides in door_sides.items() for side in sides]
    edges += [
        Edge("corridor_south", "corridor_corner", EdgeSkill.TURN),
        Edge("corridor_corner", "corridor_east", EdgeSkill.TURN),
        Edge("room_4", "dock", EdgeSkill.DOCKING),
    ]
    graph = ConnectivityGraph(tuple(places), tuple(edges))

    crate_defaults = (
        ObjectPlacement("crate_1", *p(6.0, 5.2), 0.3),
        ObjectPlacement("crate_2", *p(8.8, 9.2), 0.3),
    )
    objects = [_box_object(o.name, o.x, o.y, (0.2, 0.2, 0.3)) for o in crate_defaults]
    free_areas = [rect for _, rect in areas.values()]

    def sample(start: str, rng: np.random.Generator, camera: CameraRays) -> StartState:
        if start == "corridor":
            x, y = p(1.0, 1.0)
            return StartState(Pose2D(x, y, 0.0), 0.0, 0.0, crate_defaults)
        if start == "dock_front":
            facing = dock.pose.theta
            mx, my = dock.mouth
            pose = Pose2D(mx - 1.5 * math.cos(facing), my - 1.5 * math.sin(facing), facing)
            return StartState(pose, 0.0, 0.0, crate_defaults)
        clearance = geometry.bumper_radius + 0.1
        for _ in range(_MAX_SAMPLING_ATTEMPTS):
            rect = free_areas[int(rng.integers(len(free_areas)))].shrunk(clearance)
            x = float(rng.uniform(rect.x_min, rect.x_max))
            y = float(rng.uniform(rect.y_min, rect.y_max))
            if _robot_clear_of(x, y, crate_defaults, 0.6):
                return StartState(Pose2D(x, y, float(rng.uniform(-math.pi, math.pi))), 0.0, 0.0, crate_defaults)
        raise _sampling_failed("rooms", start)

    west, south = p(0, 0)
    east, north = p(12, 10)
    return WorldSpec(
        name="rooms",
        mjcf=_document(
            "rooms", robot, Rect(west - recess_depth, east, south, north), boxes, objects,
            timestep, camera_size,
        ),
        bounds=Rect(west - recess_depth, east - WALL_THICKNESS / 2, south + WALL_THICKNESS / 2, north - WALL_THICKNESS / 2),
        starts=ROOMS_STARTS,
        default_start="random",
        movable_objects=tuple(o.name for o in crate_defaults),
        sample_start=sample,
        dock=dock,
        graph=graph,
    )


WorldBuilder = Callable[[RobotMJCF, RobotGeometry, float, tuple[int, int]], WorldSpec]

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
