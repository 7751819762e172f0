"""The ``ad web`` command (an ``ad_arch.commands`` entry point): light, aiohttp is imported when it runs."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal

from ..cli.command import Command
from ..errors import ConfigError
from ..zenoh_config import DEFAULT_ENDPOINT, MODES, ZenohOptions

DEFAULT_LISTEN = "127.0.0.1:8080"


def parse_listen(value: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:8080`` for IPv6) as (host, port); port 0 picks a free one."""
    host, sep, port = value.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ConfigError(f"--listen {value!r} is not HOST:PORT; give e.g. {DEFAULT_LISTEN}")
    return host.strip("[]"), int(port)


def add_web_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--listen", default=DEFAULT_LISTEN, metavar="HOST:PORT",
                        help=f"where the page is served (default {DEFAULT_LISTEN}: this host only)")
    parser.add_argument("--camera-fps", type=float, default=30.0, help="most camera frames sent per second")
    parser.add_argument("--camera-width", type=int, default=320, help="width of the camera view, px")
    # The zenoh options of every command, but --listen: here it is the page's address.
    group = parser.add_argument_group("zenoh")
    group.add_argument("--zenoh-mode", choices=MODES, default=None, help="zenoh session mode (env AD_ZENOH_MODE)")
    group.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                       help=f"endpoint to connect to, repeatable (env AD_ZENOH_CONNECT; default {DEFAULT_ENDPOINT})")
    group.add_argument("--robot", default=None, help="robot namespace (env AD_ROBOT)")
    group.add_argument("--zenoh-config", default=None, metavar="FILE",
                       help="zenoh JSON5 config, e.g. the secure profile's user role (env AD_ZENOH_CONFIG)")
    parser.set_defaults(handler=run_web)


def run_web(args: argparse.Namespace) -> int:
    from ..client import Client
    from .actions import Actions
    from .observer import SystemObserver
    from .server import WebServer, serve

    if not args.camera_fps > 0 or args.camera_width < 16:
        raise ConfigError("--camera-fps must be positive and --camera-width at least 16 px")
    host, port = parse_listen(args.listen)
    zenoh_args = argparse.Namespace(**{**vars(args), "listen": None})
    with Client.connect(ZenohOptions.from_args(zenoh_args)) as client:
        observer = SystemObserver(client)
        observer.start()
        actions = Actions(client)
        try:
            server = WebServer(observer, actions, camera_fps=args.camera_fps, camera_width=args.camera_width)

            async def main() -> None:
                task = asyncio.create_task(serve(server, host, port))
                loop = asyncio.get_running_loop()
                for sig in (signal.SIGINT, signal.SIGTERM):
                    loop.add_signal_handler(sig, task.cancel)
                with contextlib.suppress(asyncio.CancelledError):
                    await task

            asyncio.run(main())
        finally:
            actions.close()
            observer.close()
    return 0


WEB = Command("web", "a live web view of the running system, with actions (needs the 'web' extra)",
              add_web_arguments)
