"""The commands ``ad record``, ``ad replay``, ``ad info`` and ``ad foxglove`` (``ad_arch.commands`` entry points).

This module is light: ``ad --help`` imports it for the commands' lines; the ``mcap`` and
``foxglove-sdk`` modules (the ``record`` extra) are imported when one of the commands runs.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from pathlib import Path

from ..cli.command import ArgumentAdder, Command, Handler, add_standard_arguments
from ..errors import RecordingError
from ..extras import require
from ..keys import KeyLayout
from ..zenoh_config import MODES, ZenohOptions, open_session
from .selection import resolve_selection


def _stop_on_signals() -> threading.Event:
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    return done


# ------------------------------------------------------------------ ad record


def add_record_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("refs", nargs="*", metavar="REF|KEYEXPR",
                        help="what to record: sensors/camera, watch/*, full keys (default: the whole robot)")
    parser.add_argument("-o", "--output", type=Path, metavar="FILE.mcap", help="the file to write (required)")
    parser.add_argument("--info", type=Path, metavar="FILE.mcap", help="show a recording instead (as `ad info`)")
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    parser.add_argument("--exclude", action="append", default=[], metavar="KEYEXPR",
                        help="leave out the keys this key expression (or ref) includes; repeatable")
    parser.add_argument("--foxglove", action=argparse.BooleanOptionalAction, default=True,
                        help="also write Foxglove-typed channels (images, poses, scans, logs)")
    parser.add_argument("--jpeg", action="store_true", help="camera views as foxglove.CompressedImage (JPEG)")
    add_standard_arguments(parser, timeout=None)


def run_record(args: argparse.Namespace) -> int:
    from .recorder import Recorder, format_channel_table

    if args.info is not None:
        args.file = args.info
        return run_info(args)
    if args.output is None:
        raise RecordingError("give the file to record into with -o FILE.mcap (or --info FILE.mcap to show one)")
    if args.duration is not None and not args.duration > 0:
        raise RecordingError(f"--duration must be a positive number of seconds, got {args.duration}")
    options = ZenohOptions.from_args(args)
    keys = KeyLayout(options.robot)
    selection = resolve_selection(keys, args.refs)
    exclude = [resolve_selection(keys, [e])[0] for e in args.exclude]
    done = _stop_on_signals()
    session = open_session(options)
    try:
        recorder = Recorder(session, args.output, selection, keys=keys, exclude=exclude, foxglove=args.foxglove,
                            jpeg=args.jpeg)
        recorder.start()
        print(f"recording {' '.join(selection)} -> {args.output} (Ctrl-C to stop)", file=sys.stderr, flush=True)
        tty = sys.stderr.isatty()
        last_samples, last_bytes, last_time = 0, 0, time.monotonic()
        deadline = None if args.duration is None else time.monotonic() + args.duration
        while not done.wait(min(1.0, max(0.0, deadline - time.monotonic())) if deadline else 1.0):
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                break
            samples, size = recorder.samples, recorder.received_bytes
            line = (f"{samples} samples, {(samples - last_samples) / (now - last_time):.0f}/s, "
                    f"{size / 1e6:.1f} MB, {(size - last_bytes) / 1e6 / (now - last_time):.2f} MB/s, "
                    f"{recorder.elapsed:.0f} s")
            print(f"\r{line}   " if tty else line, end="" if tty else "\n", file=sys.stderr, flush=True)
            last_samples, last_bytes, last_time = samples, size, now
        if tty:
            print(file=sys.stderr)
        summary = recorder.stop()
    finally:
        session.close()
    if args.json:
        print(json.dumps({"file": str(summary.path), "samples": summary.samples, "elapsed": summary.elapsed,
                          "selection": list(summary.selection), "silent": list(summary.silent),
                          "channels": [{"topic": c.topic, "schema": c.schema, "encoding": c.message_encoding,
                                        "count": c.count, "bytes": c.bytes, "rate": c.rate}
                                       for c in summary.channels]}), flush=True)
        return 0
    print(format_channel_table(summary), flush=True)
    return 0


# ------------------------------------------------------------------ ad replay


def add_replay_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, metavar="FILE.mcap")
    parser.add_argument("--rate", type=float, default=1.0, metavar="X", help="speed factor (2 = twice as fast)")
    parser.add_argument("--loop", action="store_true", help="start again at the end")
    parser.add_argument("--only", action="append", default=[], metavar="KEYEXPR",
                        help="replay only the keys this key expression (or ref) includes; repeatable")
    parser.add_argument("--start", type=float, default=0.0, metavar="S", help="seconds into the recording to begin")
    parser.add_argument("--end", type=float, default=None, metavar="S", help="seconds into the recording to stop")
    parser.add_argument("--with-commands", action="store_true",
                        help="also publish the recorded actuator commands (they drive whatever robot listens)")
    add_standard_arguments(parser, timeout=None)


def run_replay(args: argparse.Namespace) -> int:
    from .replayer import Replayer

    options = ZenohOptions.from_args(args)
    robot = args.robot  # the namespace to replay into: the recorded one unless given
    done = _stop_on_signals()
    session = open_session(options)
    try:
        replayer = Replayer(session, args.file, robot=robot, rate=args.rate, loop=args.loop, only=args.only,
                            start=args.start, end=args.end, with_commands=args.with_commands)
        print(f"replaying {args.file} ({replayer.contents.duration:.1f} s, {len(replayer.channels)} channels) "
              f"into robot {replayer.robot} at rate {args.rate:g}", file=sys.stderr, flush=True)
        def stop_on_signal() -> None:
            done.wait()
            replayer.stop()

        threading.Thread(target=stop_on_signal, daemon=True).start()
        with replayer:
            stats = replayer.run()
    finally:
        session.close()
    if args.json:
        print(json.dumps({"file": str(args.file), "robot": replayer.robot, "published": stats.published,
                          "per_key": stats.per_key, "commands_left_out": stats.commands_left_out}), flush=True)
        return 0
    print(f"published {stats.published} messages on {len(stats.per_key)} keys", flush=True)
    if stats.commands_left_out:
        print(f"left out {stats.commands_left_out} actuator commands (replay them with --with-commands)", flush=True)
    return 0


# ------------------------------------------------------------------ ad info


def add_info_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, metavar="FILE.mcap")
    parser.add_argument("--json", action="store_true", help="machine-readable output")


def run_info(args: argparse.Namespace) -> int:
    from .info import contents_as_json, format_info
    from .reading import read_contents

    contents = read_contents(args.file)
    print(json.dumps(contents_as_json(contents)) if args.json else format_info(contents))
    return 0


# ------------------------------------------------------------------ ad foxglove


def add_foxglove_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--listen", dest="ws_listen", default="127.0.0.1:8765", metavar="HOST:PORT",
                        help="where the WebSocket server listens (default 127.0.0.1:8765, loopback only)")
    parser.add_argument("--jpeg", action="store_true", help="camera frames as foxglove.CompressedImage (JPEG)")
    # The zenoh options, but for --listen (the WebSocket's here): the bridge is a client of the system.
    group = parser.add_argument_group("zenoh")
    group.add_argument("--zenoh-mode", choices=MODES, default=None, help="zenoh session mode (env AD_ZENOH_MODE)")
    group.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                       help="endpoint to connect to, repeatable (env AD_ZENOH_CONNECT)")
    group.add_argument("--robot", default=None, help="robot namespace (env AD_ROBOT)")
    group.add_argument("--zenoh-config", default=None, metavar="FILE",
                       help="zenoh JSON5 config (env AD_ZENOH_CONFIG; the user role's under the secure profile)")
    parser.add_argument("--json", action="store_true", help="the bridge's address as one JSON object")
    parser.set_defaults(listen=None)


def run_foxglove(args: argparse.Namespace) -> int:
    from .bridge import FoxgloveBridge, parse_listen

    host, port = parse_listen(args.ws_listen)
    options = ZenohOptions.from_args(args)
    done = _stop_on_signals()
    session = open_session(options)
    try:
        bridge = FoxgloveBridge(session, KeyLayout(options.robot), host=host, port=port, jpeg=args.jpeg)
        url = f"ws://{host}:{bridge.port}"
        print(json.dumps({"robot": options.robot, "foxglove": url}) if args.json
              else f"Foxglove bridge for robot {options.robot} on {url} (Ctrl-C to stop)", flush=True)
        try:
            done.wait()
        finally:
            bridge.close()
    finally:
        session.close()
    return 0


def _command(name: str, help_text: str, adder: ArgumentAdder, handler: Handler) -> Command:
    def add_arguments(parser: argparse.ArgumentParser) -> None:
        require("mcap", f"`ad {name}`")
        require("foxglove", f"`ad {name}`")
        adder(parser)
        parser.set_defaults(handler=handler)
    return Command(name, help_text, add_arguments)


RECORD = _command("record", "record the robot's samples into an MCAP file (Foxglove-readable)",
                  add_record_arguments, run_record)
REPLAY = _command("replay", "replay an MCAP recording into a robot namespace, with its timing",
                  add_replay_arguments, run_replay)
INFO = _command("info", "show an MCAP recording's channels, schemas, counts and time span",
                add_info_arguments, run_info)
FOXGLOVE = _command("foxglove", "serve the live system to Foxglove or Lichtblick over a WebSocket",
                    add_foxglove_arguments, run_foxglove)
