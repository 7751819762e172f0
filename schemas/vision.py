"""Messages of the visual skills: where the target is in the image, and how the approach goes.

Pixel offsets follow ``schemas.robot``: from the image centre, x to the right, y down, in pixels
of the frame that was processed (pixel column ``i`` covers ``[i - W/2, i + 1 - W/2)``).
"""

from __future__ import annotations

import enum

from pydantic import Field, model_validator

from .base import Message


class TargetColour(str, enum.Enum):
    """Colours object_center can look for; each is a saturated, bright hue band (see the skill)."""

    RED = "red"
    GREEN = "green"
    BLUE = "blue"
    YELLOW = "yellow"


class ObjectCenter(Message):
    """The target in one camera frame, or the report that it is not there.

    ``radius`` is the apparent radius ``sqrt(area / pi)`` of the largest blob of the colour, in
    px, and ``width``/``height`` its bounding box; ``touches_border`` says the blob reaches the
    image edge, so it may be cut off and its centre and radius are then biased. With ``found``
    False every blob field is None.
    """

    stamp: float  # the camera frame's stamp
    frame: int = Field(ge=0)
    # The activation's tag (object_center's `tag` parameter): tells an activator this
    # activation's centres from the last one an earlier activation left in the data object.
    tag: str = ""
    image_width: int = Field(gt=0)
    image_height: int = Field(gt=0)
    colour: TargetColour
    found: bool
    x: float | None = None
    y: float | None = None
    radius: float | None = Field(default=None, gt=0.0)
    area: float | None = Field(default=None, gt=0.0)
    width: int | None = Field(default=None, gt=0)
    height: int | None = Field(default=None, gt=0)
    touches_border: bool = False

    @model_validator(mode="after")
    def _fields_match_found(self) -> ObjectCenter:
        blob = {"x": self.x, "y": self.y, "radius": self.radius, "area": self.area, "width": self.width,
                "height": self.height}
        if self.found:
            missing = [name for name, value in blob.items() if value is None]
            if missing:
                raise ValueError(f"a found object needs {missing}; set them or found=False")
        else:
            present = [name for name, value in blob.items() if value is not None]
            if present:
                raise ValueError(f"an object that was not found has no {present}; leave them None")
        return self


class ApproachPhase(str, enum.Enum):
    CENTRING = "centring"  # the body is not aligned with the turret yet: turn on the spot
    DRIVING = "driving"  # moving towards the target
    ARRIVED = "arrived"  # at the stop distance, holding until it is confirmed
    LOST = "lost"  # the target is not in the image: stopped, waiting for it


class ApproachStatus(Message):
    """The approach skill's view of the target, published at its rate.

    ``distance`` is the estimated plan distance (m) from the robot's centre to the target's,
    from the target's apparent size, and ``target_height`` its height (m); ``goal`` is the
    distance the skill stops at (see skills/approach.py) and ``distance_error`` is
    ``distance - goal``. They are None while the target is not seen whole.
    """

    stamp: float
    phase: ApproachPhase
    distance: float | None = None
    target_height: float | None = None
    goal: float | None = None
    distance_error: float | None = None
    body_turret_angle: float | None = None  # rad, body heading minus turret heading
    forward_speed: float = 0.0  # m/s, the approach's own contribution to the base command
    lost_for: float = Field(default=0.0, ge=0.0)  # s since the target was last seen
