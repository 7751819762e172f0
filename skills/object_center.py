"""object_center: finds the target of a colour in each camera frame and publishes its centre (Sec. 4.3).

Perceptive, stepped on each frame of the camera sensor. OpenCV: HSV threshold for the colour,
the largest connected blob, its centroid (moments) and apparent radius ``sqrt(area / pi)``.
The centre is in pixels from the image centre, x right, y down. When no blob of at least
``min_area`` pixels is in the frame it still publishes (``found=False``) so its consumers keep
stepping, and on the change from seen to unseen it reports "not found" and emits ``not_found``
(``found`` when the target is back). Every centre carries the activation's ``tag`` parameter.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from pydantic import Field

from ad_arch import Level, Params, Skill, SkillKind, from_sensor, register
from ad_arch.extras import require
from schemas.robot import CameraImage, PixelEncoding
from schemas.vision import ObjectCenter, TargetColour

if TYPE_CHECKING:
    import cv2
else:  # OpenCV is the vision extra: without it, loading this skill names the extra to install
    cv2 = require("cv2", "skill object_center")

# OpenCV hue runs 0-179; red wraps around 0, so it takes two bands.
HUE_BANDS: dict[TargetColour, tuple[tuple[int, int], ...]] = {
    TargetColour.RED: ((0, 10), (170, 179)),
    TargetColour.YELLOW: ((20, 35),),
    TargetColour.GREEN: ((45, 85),),
    TargetColour.BLUE: ((100, 130),),
}


class ObjectCenterParams(Params):
    colour: TargetColour = TargetColour.RED
    min_saturation: int = Field(default=120, ge=0, le=255, description="HSV saturation a target pixel needs")
    min_value: int = Field(default=60, ge=0, le=255, description="HSV value (brightness) a target pixel needs")
    min_area: int = Field(default=4, ge=1, description="smallest blob, in px, that counts as the target")
    tag: str = Field(default="", max_length=64, description="copied into every ObjectCenter of this activation")


def find_blob(image: CameraImage, params: ObjectCenterParams) -> ObjectCenter:
    """The largest blob of ``params.colour`` in ``image`` (the skill's step, without the framework)."""
    if image.encoding is PixelEncoding.MONO8:
        raise ValueError("object_center needs a colour image (rgb8 or bgr8); the camera sends mono8")
    pixels = image.to_array()
    code = cv2.COLOR_RGB2HSV if image.encoding is PixelEncoding.RGB8 else cv2.COLOR_BGR2HSV
    hsv = cv2.cvtColor(pixels, code)
    mask = np.zeros(hsv.shape[:2], dtype=np.uint8)
    for low, high in HUE_BANDS[params.colour]:
        mask |= cv2.inRange(hsv, (low, params.min_saturation, params.min_value), (high, 255, 255))
    missing = ObjectCenter(stamp=image.stamp, frame=image.frame, image_width=image.width, image_height=image.height,
                           colour=params.colour, tag=params.tag, found=False)
    # Labelling costs by the area it scans (0.6 ms for a whole 320x240 mask, most of the step), so it
    # runs on the bounding box of the mask's pixels: every blob lies inside it, labelled in the same order.
    x0, y0, box_width, box_height = cv2.boundingRect(mask)
    if box_width == 0:
        return missing
    _, _, stats, centroids = cv2.connectedComponentsWithStats(
        mask[y0:y0 + box_height, x0:x0 + box_width], connectivity=8)
    largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    area = float(stats[largest, cv2.CC_STAT_AREA])
    if area < params.min_area:
        return missing
    left, top = x0 + stats[largest, cv2.CC_STAT_LEFT], y0 + stats[largest, cv2.CC_STAT_TOP]
    right = left + stats[largest, cv2.CC_STAT_WIDTH]
    bottom = top + stats[largest, cv2.CC_STAT_HEIGHT]
    cx, cy = x0 + centroids[largest][0], y0 + centroids[largest][1]
    # Pixel index i has its centre at i + 0.5 - W/2 from the image centre.
    return ObjectCenter(
        stamp=image.stamp, frame=image.frame, image_width=image.width, image_height=image.height,
        colour=params.colour, tag=params.tag, found=True,
        x=float(cx) + 0.5 - image.width / 2.0, y=float(cy) + 0.5 - image.height / 2.0,
        radius=math.sqrt(area / math.pi), area=area, width=int(right - left), height=int(bottom - top),
        touches_border=bool(left == 0 or top == 0 or right == image.width or bottom == image.height))


@register
class ObjectCenterSkill(Skill):
    name = "object_center"
    level = Level.AUTOMATIC
    kind = SkillKind.PERCEPTIVE
    params = ObjectCenterParams
    inputs = {"camera": from_sensor("camera", CameraImage, trigger=True)}
    outputs = {"center": ObjectCenter}
    events = {"not_found": ObjectCenter, "found": ObjectCenter}
    trigger = "camera"

    def __init__(self) -> None:
        self.config: ObjectCenterParams | None = None
        self.seen: bool | None = None

    def on_activate(self, params: ObjectCenterParams) -> None:
        self.config = params
        self.seen = None

    def step(self, camera: CameraImage | None) -> ObjectCenter | None:
        if camera is None or self.config is None:
            return None
        center = find_blob(camera, self.config)
        if center.found != self.seen:
            if not center.found:
                self.report(detail=f"object not found: no {self.config.colour.value} blob in frame {camera.frame}")
            self.emit("found" if center.found else "not_found", center)
            self.seen = center.found
        return center

    def on_deactivate(self) -> None:
        self.config = None
