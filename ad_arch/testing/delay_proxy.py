"""A TCP proxy that delays what it forwards, each way: a slow link between two routers where the
kernel has no ``netem`` queueing discipline.

    python -m ad_arch.testing.delay_proxy --listen 127.0.0.1:7448 --to 10.77.0.1:7447 --delay-ms 20

Every chunk read on one side is written to the other ``--delay-ms`` after it was read, in order.
``SIGUSR1`` turns the delay on and ``SIGUSR2`` off, so a drill can slow a live link and restore
it without the routers reconnecting; ``--start-off`` starts with it off. When the far side cannot
be reached (the link is down) the connection is closed at once, so the connecting router retries.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys
import time

UPSTREAM_CONNECT_TIMEOUT_S = 1.0
CHUNK = 64 * 1024


class Delay:
    def __init__(self, seconds: float, *, on: bool) -> None:
        self.seconds = seconds
        self.on = on

    def now(self) -> float:
        return self.seconds if self.on else 0.0


async def _pump(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, delay: Delay) -> None:
    queue: asyncio.Queue[tuple[float, bytes]] = asyncio.Queue()

    async def read() -> None:
        while data := await reader.read(CHUNK):
            await queue.put((time.monotonic() + delay.now(), data))
        await queue.put((0.0, b""))

    async def write() -> None:
        while True:
            due, data = await queue.get()
            if not data:
                break
            if (wait := due - time.monotonic()) > 0:
                await asyncio.sleep(wait)
            writer.write(data)
            await writer.drain()

    try:
        await asyncio.gather(read(), write())
    except (ConnectionError, OSError):
        pass
    finally:
        writer.close()
        with contextlib.suppress(ConnectionError, OSError):
            await writer.wait_closed()


async def _serve(listen: tuple[str, int], target: tuple[str, int], delay: Delay) -> None:
    async def on_client(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            up_reader, up_writer = await asyncio.wait_for(asyncio.open_connection(*target),
                                                          UPSTREAM_CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError):
            writer.close()
            return
        await asyncio.gather(_pump(reader, up_writer, delay), _pump(up_reader, writer, delay))

    loop = asyncio.get_running_loop()
    loop.add_signal_handler(signal.SIGUSR1, lambda: setattr(delay, "on", True))
    loop.add_signal_handler(signal.SIGUSR2, lambda: setattr(delay, "on", False))
    server = await asyncio.start_server(on_client, *listen)
    print(f"delay proxy {listen[0]}:{listen[1]} -> {target[0]}:{target[1]}, {delay.seconds * 1000:g} ms each way "
          f"({'on' if delay.on else 'off'})", flush=True)
    async with server:
        await server.serve_forever()


def _address(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit():
        raise argparse.ArgumentTypeError(f"{text!r} is not HOST:PORT (e.g. 127.0.0.1:7448)")
    return host, int(port)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ad_arch.testing.delay_proxy", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--listen", type=_address, required=True, help="HOST:PORT to accept on")
    parser.add_argument("--to", type=_address, required=True, help="HOST:PORT to forward to")
    parser.add_argument("--delay-ms", type=float, default=20.0, help="added each way (default 20)")
    parser.add_argument("--start-off", action="store_true", help="no delay until SIGUSR1")
    args = parser.parse_args(argv)
    if args.delay_ms < 0:
        parser.error(f"--delay-ms {args.delay_ms:g}: give a delay of 0 ms or more")
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(_serve(args.listen, args.to, Delay(args.delay_ms / 1000.0, on=not args.start_off)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
