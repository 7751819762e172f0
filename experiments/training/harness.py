"""The skills' own classes and step() code, run in this process against a SimWorld.

The same route as the processes in the simulator's lockstep mode, without zenoh in between:
:class:`InProcessPipeline` is a :class:`~experiments.training.pipeline.Pipeline` over
:class:`simulator.inprocess.WorldSkillRunner`, which runs each skill in an
:class:`ad_arch.testing.SkillHarness`. Each step advances the physics by one control period,
samples the sensors at its end (the simulator's own sensor table), steps every input-driven
skill whose trigger got a new value (camera -> object_center -> watch; turret -> orientation),
then every rate-driven skill once (a complex skill, approach, combines its children's commands
with the framework's ``Combiner``, also on each child command when its rule's timing says so),
and applies the commands for the next period. As the server does, a skill just activated steps
once on the latest value of its trigger (a sensor answers with its sample of the reset), and a
rate-driven one at once. Long-term memory is the real memory server, on a zenoh session private
to this process (``session`` and ``keys`` reach it; ``memory_dir`` keeps its records). Asking for
another skill's status is refused.

For the benchmark's speed and its proportional controllers (which are not registered skills):
the lockstep pipeline gives the same watch and orientation cycles, bit for bit
(tests/test_approach.py checks it).
"""

from __future__ import annotations

import json
import tempfile
import uuid
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import zenoh

from ad_arch.keys import KeyLayout
from ad_arch.learning.messages import LearningStep
from ad_arch.memory import MemoryClient, MemoryServer, MemoryStore
from ad_arch.registry import skill_class
from ad_arch.skill import Params, Skill
from experiments.training.pipeline import DEFAULT_CONTROL_HZ, Tick
from schemas.control import SkillReport
from schemas.robot import Odometry
from schemas.vision import ApproachStatus, ObjectCenter
from simulator import messages
from simulator.inprocess import WorldSkillRunner
from simulator.schedule import steps_for
from simulator.sensors import sensor
from simulator.world import SimConfig, SimWorld


def _private_session() -> zenoh.Session:
    config = zenoh.Config()
    for key, value in (("mode", "peer"), ("scouting/multicast/enabled", False),
                       ("listen/endpoints", []), ("connect/endpoints", [])):
        config.insert_json5(key, json.dumps(value))
    return zenoh.open(config)


class InProcessPipeline:
    """A SimWorld and the skills, stepped together; see the module docstring.

    ``skills`` maps a skill name to its class where it should not be the registered one
    (the benchmark's proportional controllers take the names watch and orientation).
    """

    def __init__(self, config: SimConfig | None = None, *, control_hz: float = DEFAULT_CONTROL_HZ,
                 memory_dir: Path | None = None, skills: Mapping[str, type[Skill]] | None = None) -> None:
        config = config or SimConfig()
        self.world = SimWorld(config)
        classes = dict(skills or {})
        self._memory_tmp: tempfile.TemporaryDirectory[str] | None = None
        if memory_dir is None:
            self._memory_tmp = tempfile.TemporaryDirectory(prefix="ad-memory-")
            memory_dir = Path(self._memory_tmp.name)
        self.memory_dir = memory_dir
        self.session = _private_session()
        self.keys = KeyLayout(f"inprocess-{uuid.uuid4().hex[:8]}")
        self._memory = MemoryServer(self.session, self.keys, MemoryStore(self.memory_dir))
        self.runner = WorldSkillRunner(
            self.world, steps_for(1.0 / control_hz, config.timestep) * config.timestep,
            skill_classes=lambda name: classes.get(name) or skill_class(name),
            memory_for=lambda skill: MemoryClient(self.session, self.keys, writer=skill.name))

    @property
    def period(self) -> float:
        return self.runner.period

    def close(self) -> None:
        self.runner.close()
        self._memory.close()
        self.session.close()
        self.world.close()
        if self._memory_tmp is not None:
            self._memory_tmp.cleanup()

    def __enter__(self) -> InProcessPipeline:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def reset(self, seed: int, start: str) -> None:
        self.runner.reset(seed, start)

    def activate(self, skill: str, params: Params | Mapping[str, Any]) -> None:
        self.runner.activate(skill, params)

    def deactivate(self, skill: str) -> SkillReport:
        return self.runner.deactivate(skill)

    def step(self) -> Tick:
        self.runner.step()
        return self._tick(self.world.time)

    def settle(self) -> Tick:
        """The system now, without advancing: what the skills did on the latest samples."""
        return self._tick(self.world.time)

    def _tick(self, stamp: float) -> Tick:
        latest = self.runner.latest
        learning = {key.split("/")[0]: value for key, value in latest.items()
                    if key.endswith("/learning") and isinstance(value, LearningStep) and value.stamp == stamp}
        center = latest.get("object_center/center")
        approach = latest.get("approach/status")
        odometry = sensor("odometry").sample(self.world, stamp, 0)
        return Tick(time=stamp, learning=learning,
                    center=center if isinstance(center, ObjectCenter) and center.stamp == stamp else None,
                    approach=approach if isinstance(approach, ApproachStatus) and approach.stamp == stamp else None,
                    truth=messages.ground_truth(self.world, stamp),
                    odometry=odometry if isinstance(odometry, Odometry) else None,
                    finished=self.runner.take_finished())
