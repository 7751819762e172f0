"""MJCF text of a world: boxes, movable objects and the document that holds them and the robot."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from schemas.maps import Rect
from simulator.robot import WORLD_CONAFFINITY, WORLD_CONTYPE, RobotMJCF
from simulator.worlds.geometry import Box

TARGET_RADIUS = 0.10
TARGET_RGBA = (1.0, 0.0, 0.0, 1.0)


def f(value: float) -> str:
    return f"{value:.9g}"


def vec(*values: float) -> str:
    return " ".join(f(v) for v in values)


def box_xml(box: Box) -> str:
    return (
        f'<geom name="{box.name}" class="world" type="box" material="{box.material}" '
        f'pos="{vec(box.x, box.y, box.z)}" size="{vec(box.hx, box.hy, box.hz)}"/>'
    )


@dataclass(frozen=True)
class MovableObject:
    name: str
    xml: str  # the mocap body, at its default position


def target_object(x: float, y: float, z: float) -> MovableObject:
    """The saturated red ball on a grey pole (the only red thing in any world)."""
    # The pole runs 2 m down from the ball; mocap bodies do not collide with the floor, so the
    # part below ground is simply hidden by it.
    r, g, b, a = TARGET_RGBA
    xml = f"""
    <body name="target" mocap="true" pos="{vec(x, y, z)}">
      <geom name="target_ball" class="world" type="sphere" size="{f(TARGET_RADIUS)}"
            rgba="{vec(r, g, b, a)}"/>
      <geom name="target_pole" class="world" type="cylinder" size="0.015 1.0" pos="0 0 -1.0"
            material="pole"/>
    </body>"""
    return MovableObject("target", xml)


def box_object(name: str, x: float, y: float, half: tuple[float, float, float]) -> MovableObject:
    xml = f"""
    <body name="{name}" mocap="true" pos="{vec(x, y, half[2])}">
      <geom name="{name}_geom" class="world" type="box" size="{vec(*half)}" material="crate"/>
    </body>"""
    return MovableObject(name, xml)


def document(
    name: str,
    robot: RobotMJCF,
    bounds: Rect,
    boxes: Sequence[Box],
    objects: Sequence[MovableObject],
    timestep: float,
    camera_size: tuple[int, int],
) -> str:
    cx, cy = bounds.centre
    # Orthographic fovy is a length: the square overhead image covers the larger side plus a border.
    overhead_span = max(bounds.width, bounds.height) + 0.6
    floor_half = max(bounds.width, bounds.height) / 2.0 + 1.0
    width, height = camera_size
    geoms = "\n    ".join(box_xml(b) for b in boxes)
    bodies = "".join(o.xml for o in objects)
    return f"""<mujoco model="{name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{f(timestep)}" integrator="implicitfast"/>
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
    <light name="sun" directional="true" pos="{vec(cx, cy, 6)}" dir="0.2 0.3 -1"
           diffuse="0.55 0.55 0.55" specular="0 0 0" castshadow="false"/>
    <camera name="topdown" pos="{vec(cx, cy, 12)}" projection="orthographic" fovy="{f(overhead_span)}"/>
    <geom name="floor" class="world" type="plane" material="floor"
          pos="{vec(cx, cy, 0)}" size="{vec(floor_half, floor_half, 0.1)}"/>
    {geoms}{bodies}{robot.worldbody}
  </worldbody>
  <actuator>{robot.actuator}
  </actuator>
  <sensor>{robot.sensor}
  </sensor>
</mujoco>
"""
