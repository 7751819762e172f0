"""Site maps as data: the walls, door openings, dock and connectivity graph the robot knows of a world.

A site map is what is known of a place before the robot moves in it. The simulator builds a
world's walls, openings and dock from its map, so the two cannot drift apart; the skills plan
routes over the graph and dock at the dock's pose, without a physics model. The maps ship as
package data, ``schemas/data/maps/<name>.json``; ``load_site_map(name)`` reads and validates one.
A map is a ``Message``, so it can also be kept as a long-term memory record.

Map frame: +x east, +y north, metres; headings counter-clockwise from +x. Walls are axis-aligned
centre lines; a place's area is the free floor between the walls' faces.
"""

from __future__ import annotations

import enum
import json
import math
from collections import deque
from functools import cache
from importlib import resources
from typing import Protocol

from pydantic import Field, model_validator

from .base import Message
from .robot import Pose2D

MAP_NAMES = ("visual_target", "docking", "rooms")
DOCK_OPENING = "dock"  # a wall opening of this name is the dock's recess mouth


class PoseLike(Protocol):
    """Anything with a position and heading: ``Pose2D``, ``Odometry``, the simulator's truth."""

    @property
    def x(self) -> float: ...

    @property
    def y(self) -> float: ...

    @property
    def theta(self) -> float: ...


class Rect(Message):
    """An axis-aligned rectangle."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float

    @model_validator(mode="after")
    def _ordered(self) -> Rect:
        if self.x_min > self.x_max or self.y_min > self.y_max:
            raise ValueError(f"rect x {self.x_min}..{self.x_max}, y {self.y_min}..{self.y_max}: give min <= max")
        return self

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
        return Rect(x_min=self.x_min + margin, x_max=self.x_max - margin,
                    y_min=self.y_min + margin, y_max=self.y_max - margin)


class PlaceKind(str, enum.Enum):
    ROOM = "room"
    CORRIDOR = "corridor"
    CORNER = "corner"
    DOOR = "door"
    DOCK = "dock"


class EdgeSkill(str, enum.Enum):
    """Elementary action skill that takes the robot along an edge (Fig. 7, 1997 paper)."""

    DOOR_PASSING = "door_passing"
    DOCKING = "docking"
    TURN = "turn"


class Place(Message):
    """A node of the connectivity graph.

    ``x, y``: the place's reference point (room centre, door centre, docked pose).
    ``area``: floor area of rooms, corridors and corners.
    ``width``: free opening of a door (m).
    ``heading``: for a door, the direction of passage (either way along it); for the dock, the
    robot's heading when docked.
    """

    name: str = Field(min_length=1)
    kind: PlaceKind
    x: float
    y: float
    area: Rect | None = None
    width: float | None = Field(default=None, gt=0.0)
    heading: float | None = None

    @model_validator(mode="after")
    def _door_has_an_opening(self) -> Place:
        if self.kind is PlaceKind.DOOR and (self.width is None or self.heading is None):
            raise ValueError(f"place {self.name!r}: a door needs its width and heading")
        return self


class Edge(Message):
    a: str
    b: str
    skill: EdgeSkill


class ConnectivityGraph(Message):
    """Undirected graph of places; each edge names the skill that traverses it."""

    places: tuple[Place, ...]
    edges: tuple[Edge, ...]

    @model_validator(mode="after")
    def _edges_join_places(self) -> ConnectivityGraph:
        names = [p.name for p in self.places]
        if len(set(names)) != len(names):
            raise ValueError(f"places: duplicate place names in {names}")
        known = set(names)
        for edge in self.edges:
            for end in (edge.a, edge.b):
                if end not in known:
                    raise ValueError(f"edges: edge {edge.a}-{edge.b} names unknown place {end!r}")
        return self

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


class DockSpec(Message):
    """The docking station's recess and the region the robot must reach to count as docked.

    ``pose`` is where the robot's base frame is when docked, facing the station (heading
    ``pose.theta``, which is also the direction from the room into the recess). ``mouth`` is the
    centre of the recess opening.
    """

    pose: Pose2D
    mouth: tuple[float, float]
    recess_width: float = Field(gt=0.0)
    recess_depth: float = Field(gt=0.0)
    along_tolerance: float = Field(default=0.05, gt=0.0)  # m, along the recess axis
    lateral_tolerance: float = Field(default=0.05, gt=0.0)  # m, across it
    heading_tolerance: float = Field(default=0.12, gt=0.0, lt=math.pi)  # rad

    def is_docked(self, pose: PoseLike) -> bool:
        """Whether ``pose`` is in the docked region."""
        c, s = math.cos(self.pose.theta), math.sin(self.pose.theta)
        dx, dy = pose.x - self.pose.x, pose.y - self.pose.y
        along = c * dx + s * dy
        lateral = -s * dx + c * dy
        # |heading error| <= tolerance (< pi), tested without wrapping the angle.
        heading_ok = math.cos(pose.theta - self.pose.theta) >= math.cos(self.heading_tolerance)
        return abs(along) <= self.along_tolerance and abs(lateral) <= self.lateral_tolerance and heading_ok


class Wall(Message):
    """An axis-aligned wall's centre line, with openings named by the doors (or the dock) in it."""

    name: str = Field(min_length=1)
    start: tuple[float, float]
    end: tuple[float, float]
    openings: tuple[str, ...] = ()

    @model_validator(mode="after")
    def _axis_aligned(self) -> Wall:
        (x0, y0), (x1, y1) = self.start, self.end
        if x0 != x1 and y0 != y1:
            raise ValueError(f"wall {self.name!r}: walls must be axis-aligned, got {self.start} -> {self.end}")
        return self

    @property
    def horizontal(self) -> bool:
        return self.start[1] == self.end[1]


class SiteMap(Message):
    """One world's map: its walls, its dock (if any) and its connectivity graph (if any)."""

    name: str = Field(min_length=1)
    walls: tuple[Wall, ...]
    dock: DockSpec | None = None
    graph: ConnectivityGraph | None = None

    @model_validator(mode="after")
    def _consistent(self) -> SiteMap:
        for wall in self.walls:
            for opening in wall.openings:
                self.opening(opening)
        if self.graph is not None:
            for place in self.graph.places:
                if place.kind is not PlaceKind.DOCK:
                    continue
                dock = self.dock
                if dock is None or (place.x, place.y, place.heading) != (dock.pose.x, dock.pose.y, dock.pose.theta):
                    raise ValueError(f"map {self.name!r}: the graph's place {place.name!r} must be the dock's pose")
        return self

    def opening(self, name: str) -> tuple[tuple[float, float], float]:
        """(centre, free width) of the opening ``name``: a door of the graph, or the dock's mouth."""
        if name == DOCK_OPENING and self.dock is not None:
            return self.dock.mouth, self.dock.recess_width
        if self.graph is not None:
            for place in self.graph.doors():
                if place.name == name:
                    assert place.width is not None
                    return (place.x, place.y), place.width
        doors = [p.name for p in self.graph.doors()] if self.graph is not None else []
        raise ValueError(f"map {self.name!r}: no opening {name!r}; its openings are the doors {doors}"
                         + (f" and {DOCK_OPENING!r}" if self.dock is not None else ""))


@cache
def load_site_map(name: str) -> SiteMap:
    """The shipped map of world ``name`` (one of ``MAP_NAMES``), validated."""
    if name not in MAP_NAMES:
        raise ValueError(f"no site map {name!r}; the shipped maps are {', '.join(MAP_NAMES)}")
    text = resources.files("schemas").joinpath("data", "maps", f"{name}.json").read_text(encoding="utf-8")
    return SiteMap.model_validate(json.loads(text))
