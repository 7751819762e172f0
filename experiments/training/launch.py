"""Start the processes a training or demo run needs, on a private router (``ad_arch.testing.System``)."""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from ad_arch.testing import System, ad_command
from experiments.training.lockstep import lockstep_simulator_flags
from experiments.training.pipeline import DEFAULT_CONTROL_HZ

LEARNING_SKILLS = ("object_center", "watch", "orientation")
ALL_SKILLS = (*LEARNING_SKILLS, "approach")


def simulator_command(*flags: str) -> list[str]:
    return [sys.executable, "-m", "simulator", *flags]


def start_memory(system: System, directory: Path) -> None:
    process = system.start("memory", ad_command("memory", "--dir", str(directory)))
    system.wait_alive(f"{system.keys.prefix}/alive/memory", process)


def start_simulator(system: System, *, lockstep: bool, control_hz: float = DEFAULT_CONTROL_HZ, seed: int = 0,
                    start: str = "paper", extra: Sequence[str] = ()) -> None:
    flags = ["--world", "visual_target", "--seed", str(seed), "--start", start, *extra]
    if lockstep:
        flags += lockstep_simulator_flags(control_hz)
    process = system.start("sim", simulator_command(*flags))
    system.wait_alive(system.keys.alive_sim(), process)


def start_skills(system: System, skills: Sequence[str], *, sim_clock: bool,
                 names: Mapping[str, str] | None = None) -> None:
    """Start every skill process, then wait for all of them (their imports overlap).

    ``names`` gives a process a name other than its skill's (to start a skill again)."""
    env = {"AD_CLOCK": "sim" if sim_clock else "wall"}
    processes = [system.start_skill(name, env=env, wait=False, name=(names or {}).get(name)) for name in skills]
    for name, process in zip(skills, processes, strict=True):
        system.wait_alive(system.keys.alive_skill(name), process)


def start_training_system(system: System, *, memory_dir: Path, skills: Sequence[str] = LEARNING_SKILLS,
                          control_hz: float = DEFAULT_CONTROL_HZ, start: str = "paper") -> None:
    """Simulator in lockstep mode, long-term memory and the skills, every one its own process."""
    start_simulator(system, lockstep=True, control_hz=control_hz, start=start)
    start_memory(system, memory_dir)
    start_skills(system, skills, sim_clock=True)
