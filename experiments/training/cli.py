"""``ad train watch|orientation``: learning cycles through the real pipeline, in the simulator's lockstep mode.

    ad train watch --cycles 10 --seed 0                      # from the paper's start, a new network
    ad train watch --cycles 30 --start random --network remembered --ship
    ad train orientation --cycles 8 --seed 0                 # watch from memory (else shipped weights)

By default it starts its own router, simulator (lockstep), long-term memory (``--memory-dir``,
default .ad/memory; ``.ad/<project>/volumes/memory`` is the memory volume that a later ``ad up``
of that compose project uses) and skills, each a process; ``--attach`` drives a running system
instead (its simulator must run in lockstep mode with the sensors at the control rate), and
``--in-process`` runs the same skill classes in this process (experiments.training.harness).
Each cycle ends with the network stored in long-term memory (``skills/<skill>/network``);
``--ship`` also writes it to skills/weights/<skill>.msgpack.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TextIO

from ad_arch.cli import add_json_argument, print_json, progress, whole_number
from ad_arch.client import Client
from ad_arch.errors import MemoryError_
from ad_arch.learning.messages import NetworkSource
from ad_arch.learning.network import NetworkState
from ad_arch.learning.skill import memory_key, save_weights, shipped_weights_path
from ad_arch.memory import MemoryClient
from ad_arch.testing import System
from ad_arch.zenoh_config import ZenohOptions, add_zenoh_arguments
from experiments.training.cycles import CycleResult, first_learned_cycle, train_orientation, train_watch
from experiments.training.harness import InProcessPipeline
from experiments.training.launch import start_training_system
from experiments.training.lockstep import LockstepPipeline
from experiments.training.pipeline import DEFAULT_CONTROL_HZ, Pipeline
from simulator.worlds.visual_target import STARTS as VISUAL_TARGET_STARTS

DEFAULT_STARTS = {"watch": "paper", "orientation": "orientation"}
DEFAULT_MEMORY_DIR = Path(".ad/memory")
BAR_WIDTH = 24


class ProgressLine:
    """On a terminal, one line on stderr rewritten after each cycle; elsewhere (a log, a pipe),
    one plain line per cycle: a ``\r`` would garble the log."""

    def __init__(self, skill: str, enabled: bool, stream: TextIO | None = None) -> None:
        self.skill, self.enabled = skill, enabled
        self.stream = stream if stream is not None else sys.stderr

    def __call__(self, result: CycleResult, cycles: int) -> None:
        if not self.enabled:
            return
        reached = (f"goal in {result.steps_to_reach} steps" if result.steps_to_reach is not None
                   else result.outcome.value)
        if not self.stream.isatty():
            self.stream.write(f"{self.skill} cycle {result.index}/{cycles}: {reached}, nodes {result.network_size}\n")
            self.stream.flush()
            return
        filled = round(BAR_WIDTH * result.index / cycles)
        self.stream.write(f"\r{self.skill} [{'#' * filled}{'.' * (BAR_WIDTH - filled)}] cycle {result.index}/{cycles}: "
                          f"{reached:<18} nodes {result.network_size:<3}")
        if result.index == cycles:
            self.stream.write("\n")
        self.stream.flush()


def add_train_arguments(subparsers: Any) -> argparse.ArgumentParser:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "train", help="learn watch or orientation through the real pipeline",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("skill", choices=sorted(DEFAULT_STARTS), help="the skill to train")
    parser.add_argument("--cycles", type=whole_number(1), default=10, help="learning cycles (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="seed of a new network and of random starts")
    parser.add_argument("--start", default=None, choices=VISUAL_TARGET_STARTS,
                        help="simulator start (default: paper for watch, orientation "
                        "for orientation; random for many positions)")
    parser.add_argument("--network", choices=[s.value for s in NetworkSource], default=NetworkSource.NEW.value,
                        help="network of the first cycle: new (default), remembered (continue), shipped")
    parser.add_argument("--memory-dir", type=Path, default=DEFAULT_MEMORY_DIR,
                        help=f"long-term memory of the system it starts (default {DEFAULT_MEMORY_DIR})")
    parser.add_argument("--control-hz", type=float, default=DEFAULT_CONTROL_HZ, help="steps per second of sim time")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--attach", action="store_true", help="drive the running system (AD_ROBOT, zenoh options)")
    where.add_argument("--in-process", action="store_true", help="the same skill classes in this process")
    parser.add_argument("--ship", action="store_true", help="also write the network to skills/weights/<skill>.msgpack")
    add_json_argument(parser, "skill, cycles (per cycle: start, outcome, steps, steps_to_reach, steps_to_goal, "
                              "success, mean_reinforcement, nodes), learned_at, nodes, memory_key, stored_in, shipped")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    add_zenoh_arguments(parser)
    parser.set_defaults(handler=run_train)
    return parser


@contextmanager
def open_pipeline(args: argparse.Namespace) -> Iterator[tuple[Pipeline, Any]]:
    """The pipeline the flags ask for, and a handle on its long-term memory (a MemoryClient or store)."""
    if args.in_process:
        args.memory_dir.mkdir(parents=True, exist_ok=True)
        with InProcessPipeline(control_hz=args.control_hz, memory_dir=args.memory_dir) as pipeline:
            yield pipeline, MemoryClient(pipeline.session, pipeline.keys, writer="ad-train")
        return
    if args.attach:
        with Client.connect(ZenohOptions.from_args(args)) as client:
            attached = LockstepPipeline(client, control_hz=args.control_hz)
            try:
                yield attached, MemoryClient(client.session, client.keys, writer="ad-train")
            finally:
                attached.close()
        return
    args.memory_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="ad-train-logs-") as logs, System(log_dir=Path(logs)) as system:
        start_training_system(system, memory_dir=args.memory_dir.resolve(), control_hz=args.control_hz)
        own = LockstepPipeline(system.client, control_hz=args.control_hz)
        try:
            yield own, MemoryClient(system.client.session, system.client.keys, writer="ad-train")
        finally:
            own.close()


def run_train(args: argparse.Namespace) -> int:
    start = args.start or DEFAULT_STARTS[args.skill]
    # With --json, stdout holds the JSON object alone and the progress line is for a person.
    line = ProgressLine(args.skill, enabled=not args.quiet and (not args.json or sys.stderr.isatty()))
    say = progress(args.json, stream=sys.stderr)
    trainer = train_watch if args.skill == "watch" else train_orientation
    with open_pipeline(args) as (pipeline, memory):
        results = trainer(pipeline, cycles=args.cycles, seed=args.seed, start=start,
                          network=NetworkSource(args.network), progress=line)
        state = memory.load(memory_key(args.skill), NetworkState)
    if state is None:
        raise MemoryError_(f"the trained {args.skill} network is not in long-term memory ({memory_key(args.skill)})")
    if not args.json:
        print_results(results)
    learned = first_learned_cycle(results)
    where = ("in-process memory" if args.in_process
             else "the running system's memory" if args.attach else args.memory_dir)
    verdict = f"learned at cycle {learned}" if learned else "not learned yet (no 3 successes in a row)"
    say(f"{args.skill}: {verdict}; {len(state.centres)} nodes; stored as {memory_key(args.skill)} in {where}")
    shipped = save_weights(state, shipped_weights_path(args.skill)) if args.ship else None
    if shipped is not None:
        say(f"shipped weights written to {shipped}")
    if args.json:
        print_json({"skill": args.skill, "cycles": [cycle_figures(r) for r in results], "learned_at": learned,
                    "nodes": len(state.centres), "memory_key": memory_key(args.skill), "stored_in": str(where),
                    "shipped": shipped})
    return 0


def cycle_figures(r: CycleResult) -> dict[str, object]:
    """One cycle's figures, as ``--json`` gives them."""
    return {"cycle": r.index, "start": r.start, "outcome": r.outcome.value, "steps": r.steps,
            "steps_to_reach": r.steps_to_reach, "steps_to_goal": r.steps_to_goal, "success": r.success,
            "mean_reinforcement": r.mean_reinforcement, "nodes": r.network_size}


def print_results(results: list[CycleResult]) -> None:
    # reached: actions until first at the goal; for good: until it stayed there; ok: a success.
    print(f"{'cycle':>5}  {'start':<12} {'outcome':<8} {'steps':>5} {'reached':>7} {'for good':>8} {'ok':>3} "
          f"{'reward':>6} {'nodes':>5}")
    for r in results:
        reward = f"{r.mean_reinforcement:.3f}" if r.mean_reinforcement is not None else "-"
        reached = str(r.steps_to_reach) if r.steps_to_reach is not None else "-"
        to_goal = str(r.steps_to_goal) if r.steps_to_goal is not None else "-"
        print(f"{r.index:>5}  {r.start:<12} {r.outcome.value:<8} {r.steps:>5} {reached:>7} {to_goal:>8} "
              f"{'yes' if r.success else 'no':>3} {reward:>6} {r.network_size:>5}")
