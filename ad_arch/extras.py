"""Optional dependencies: each heavy part of ad_arch is an extra, imported only where it is used.

    sim       mujoco                   the simulator (`ad sim`, in-process worlds)
    vision    opencv-python-headless   image processing (object_center, snapshots)
    secure    cryptography             the secure profile's certificates (`ad certs`)
    figures   matplotlib               the papers' figures
    record    mcap, foxglove-sdk       recording, replay and the Foxglove bridge (`ad record`, ...)
    web       aiohttp, opencv          the live web view (`ad web`)
    all       every one of them

A module that needs one calls :func:`require` instead of a bare import, so that a user with the
core alone gets an error naming the extra to install rather than a ModuleNotFoundError.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from .errors import MissingExtra

EXTRAS: dict[str, str] = {
    "mujoco": "sim",
    "cv2": "vision",
    "cryptography": "secure",
    "matplotlib": "figures",
    "mcap": "record",
    "foxglove": "record",
    "aiohttp": "web",
}


def require(module: str, what: str) -> ModuleType:
    """Import ``module`` (e.g. ``"cv2"``), or raise MissingExtra naming its extra; ``what`` names
    the command or skill that needs it, for the message."""
    top = module.split(".")[0]
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name != top or top not in EXTRAS:
            raise
        raise MissingExtra(EXTRAS[top], top, what) from None
