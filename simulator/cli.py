"""Command-line entry points of the simulator: ``ad sim`` and ``ad sim-snapshot``.

    ad sim --world visual_target --seed 0 --start paper --mode realtime \\
           --camera-width 320 --camera-height 240 --camera-hz 30 --watchdog 0.2 --reflex-timeout 0.15
    ad sim-snapshot --world visual_target --start paper --out docs/img

``add_sim_arguments`` adds the simulator's own flags; the zenoh options come from
``ad_arch.zenoh_config.add_zenoh_arguments``, which the caller adds as for every process.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import threading
from pathlib import Path

from ad_arch.errors import ConfigError
from ad_arch.zenoh_config import ZenohOptions
from schemas.sim import SensorRates, SimMode
from simulator.render import check_image_size
from simulator.settings import DEFAULT_REFLEX_TIMEOUT_S, DEFAULT_WATCHDOG_S, SimSettings
from simulator.snapshot import save_snapshots
from simulator.world import SimConfig
from simulator.worlds import WORLDS

log = logging.getLogger("ad.sim")


def _rate_flag(field: str) -> str:
    return f"--{field.replace('_', '-')}-hz"


def add_sim_arguments(parser: argparse.ArgumentParser) -> None:
    defaults = SimConfig()
    world = parser.add_argument_group("world")
    world.add_argument("--world", choices=sorted(WORLDS), default=defaults.world, help="which world to simulate")
    world.add_argument("--seed", type=int, default=defaults.seed, help="seed of the start, odometry errors and noise")
    world.add_argument("--start", default=None,
                       help="named start (e.g. paper, approach; default: the world's randomised default)")
    world.add_argument("--timestep", type=float, default=defaults.timestep, help="physics timestep in s")
    run = parser.add_argument_group("running")
    run.add_argument("--mode", choices=[m.value for m in SimMode], default=SimMode.REALTIME.value,
                     help="realtime: paced by the wall clock; fast: as fast as possible; "
                          "lockstep: advances only through sim/ctl/step")
    run.add_argument("--paused", action="store_true", help="start paused (realtime and fast modes)")
    run.add_argument("--watchdog", type=float, default=DEFAULT_WATCHDOG_S, metavar="SECONDS",
                     help="stop an actuator after this long without a valid command "
                          "(wall time in realtime mode, sim time otherwise)")
    run.add_argument("--reflex-timeout", type=float, default=DEFAULT_REFLEX_TIMEOUT_S, metavar="SECONDS",
                     help="a reflex override (commands on actuators/<a>/reflex) ends this long after its last "
                          "command; then the owner's commands apply again (same clock as --watchdog)")
    camera = parser.add_argument_group("camera")
    camera.add_argument("--camera-width", type=int, default=defaults.camera_width, help="image width in px")
    camera.add_argument("--camera-height", type=int, default=defaults.camera_height, help="image height in px")
    rates = parser.add_argument_group("rates (Hz of sim time; 0 turns an output off)")
    for field, info in SensorRates.model_fields.items():
        rates.add_argument(_rate_flag(field), dest=f"{field}_hz", type=float, default=info.default,
                           metavar="HZ", help=f"{field.replace('_', ' ')} rate (default {info.default:g})")


def settings_from_args(args: argparse.Namespace) -> SimSettings:
    """The validated settings; ConfigError names the flag that was wrong."""
    try:
        world = SimConfig(world=args.world, seed=args.seed, start=args.start, timestep=args.timestep,
                          camera_width=args.camera_width, camera_height=args.camera_height)
    except ValueError as exc:
        raise ConfigError(f"{exc} (simulator flags: --world, --seed, --start, --timestep, "
                          "--camera-width, --camera-height)") from None
    try:
        rates = SensorRates(**{field: getattr(args, f"{field}_hz") for field in SensorRates.model_fields})
    except ValueError as exc:
        raise ConfigError(f"rates must be >= 0 Hz: {exc}") from None
    return SimSettings(world=world, mode=SimMode(args.mode), rates=rates,
                       watchdog_timeout=args.watchdog, reflex_timeout=args.reflex_timeout,
                       start_paused=args.paused)


def run_sim(args: argparse.Namespace) -> int:
    """Serve the simulator until SIGTERM or SIGINT."""
    from simulator.server import SimServer

    settings = settings_from_args(args)
    server = SimServer(settings, ZenohOptions.from_args(args))
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: server.request_stop())
    server.start()
    try:
        server.run()
    finally:
        server.close()
        log.info("sim stopped")
    return 0


def add_snapshot_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--world", choices=sorted(WORLDS), default="visual_target")
    parser.add_argument("--start", default=None,
                        help="named start (default: paper in visual_target, the world's default elsewhere)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="docs/img", help="directory for the PNG files")
    parser.add_argument("--camera-width", type=int, default=320)
    parser.add_argument("--camera-height", type=int, default=240)
    parser.add_argument("--topdown-size", type=int, default=480, help="side of the top-down views in px")
    parser.add_argument("--all-worlds", action="store_true", help="also a top-down view of every other world")
    parser.add_argument("--json", action="store_true", help="the files written as one JSON object")


def run_snapshot(args: argparse.Namespace) -> int:
    try:
        check_image_size("--topdown-size", args.topdown_size)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    start = args.start if args.start is not None else ("paper" if args.world == "visual_target" else None)
    written = save_snapshots(args.world, start, args.seed, Path(args.out),
                             camera_size=(args.camera_width, args.camera_height),
                             topdown_size=args.topdown_size, all_worlds=args.all_worlds)
    if args.json:
        print(json.dumps({"written": [str(path) for path in written]}))
        return 0
    for path in written:
        print(path)
    return 0
