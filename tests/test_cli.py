"""The `ad` command line: every command is listed, and the light ones stay light."""

import subprocess
import sys

from ad_arch.cli import HEAVY_COMMANDS, LIGHT_COMMANDS, build_parser


def subcommands(parser) -> set[str]:
    action = next(a for a in parser._actions if a.dest == "command")
    return set(action.choices)


def test_every_command_is_either_light_or_heavy():
    assert subcommands(build_parser()) == LIGHT_COMMANDS | HEAVY_COMMANDS
    assert not LIGHT_COMMANDS & HEAVY_COMMANDS


def test_a_heavy_command_gets_its_own_arguments_and_a_typo_gets_every_choice():
    assert subcommands(build_parser("up")) == LIGHT_COMMANDS | {"up", "down", "ps", "logs"}  # one module
    assert subcommands(build_parser("alive")) == LIGHT_COMMANDS
    args = build_parser("up").parse_args(["up", "-f", "a.yaml", "-f", "b.yaml"])
    assert [str(f) for f in args.file] == ["a.yaml", "b.yaml"]
    assert subcommands(build_parser("upp")) == LIGHT_COMMANDS | HEAVY_COMMANDS


def test_healthcheck_commands_import_neither_mujoco_nor_opencv_nor_the_launcher():
    # `ad alive` / `ad ping` run every second per service under compose: they must start fast.
    code = ("import sys; from ad_arch.cli import build_parser; build_parser('alive').parse_args(['alive', 'sim']); "
            "print(sorted(m for m in ('mujoco', 'cv2', 'ad_arch.launcher', 'experiments.training', 'pytest') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_ad_get_shows_a_camera_frame_as_its_size_or_in_json_as_base64():
    import base64
    import json

    import numpy as np

    from ad_arch.cli import _show
    from schemas import decode_as, encode
    from schemas.robot import CameraImage

    pixels = np.full((240, 320, 3), 200, dtype=np.uint8)  # 0xc8: not valid UTF-8
    frame = decode_as(encode(CameraImage.from_array(pixels, stamp=1.0)), CameraImage)
    assert json.loads(_show(frame, as_json=False))["data"] == "<230400 bytes>"
    assert base64.b64decode(json.loads(_show(frame, as_json=True))["data"]) == pixels.tobytes()
