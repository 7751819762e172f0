"""LearningSkill: a sensorimotor skill whose actions come from a network learned online (Sec. 5-6).

A subclass declares its inputs, trigger and one actuator, and writes three small hooks:

- ``network_params(seed)``: the parameters of a new network;
- ``observe(**inputs)``: the step's inputs as an :class:`Observation` (normalised input, error),
  with ``x=None`` when the thing the skill acts on is not seen;
- ``command(values)``: the actuator command for an action vector.

The loop is this class's: each step it first gives the action of the previous step its
reinforcement (eq. 10 of the error observed now; 0 when the target was lost), then acts on the
new observation (eqs. 1-4); with the network's ``reward_delay`` d it is the action d steps
older that is reinforced, once its effect can be seen. An action is limited to ``limits()``
before it is sent, because the actuator refuses commands beyond its range, and the network
learns from the action performed (the ``LearningStep`` data object shows it and the
recommendation). With ``learn=False``
the skill acts greedily and leaves the network as it is.

Persistence: on activation the network comes from long-term memory (``skills/<name>/network``),
else from the one this process used last (memory unreachable), else from the weights shipped
in ``skills/weights/<name>.msgpack``, else a new one; on deactivation a network that learned is
stored in memory again. The trace and any pending action end with the activation: an
activation is one learning cycle.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from schemas import Message
from schemas.codec import DecodeError, decode_as, encode

from ..errors import MemoryError_, RemoteError, RequestTimeout, SkillContractError
from ..skill import Params, Skill
from .messages import LearningStep, NetworkOrigin, NetworkSource, NetworkSummary
from .network import NetworkParams, NetworkState, StochasticRBFNetwork, reward

log = logging.getLogger("ad.learning")
FloatArray = NDArray[np.float64]
RECENT_REWARDS = 100
MEMORY_TIMEOUT_S = 2.0


class LearningParams(Params):
    learn: bool = Field(default=True, description="explore and reinforce; false: act greedily, change nothing")
    network: NetworkSource = Field(default=NetworkSource.REMEMBERED, description="where to take the network from")
    seed: int = Field(default=0, ge=0, description="seed of a new network's weights and exploration")


@dataclass(frozen=True)
class Observation:
    """One step's view: ``x`` the network's input (None: not seen), ``error`` in the skill's
    units (for the records), ``reward_error`` in the units of the network's ``reward_k``."""

    x: FloatArray | None
    error: float | None = None
    reward_error: float | None = None
    stamp: float = 0.0


def shipped_weights_path(skill: str) -> Path:
    return Path(str(resources.files("skills") / "weights" / f"{skill}.msgpack"))


def load_shipped_weights(skill: str) -> NetworkState | None:
    path = shipped_weights_path(skill)
    if not path.exists():
        return None
    try:
        return decode_as(path.read_bytes(), NetworkState)
    except DecodeError as exc:
        raise SkillContractError(f"shipped weights {path} do not decode ({exc}); retrain them with "
                                 f"`ad train {skill} --ship`") from exc


def save_weights(state: NetworkState, path: Path) -> Path:
    """Write ``state`` as shipped weights: the network without its reward history (kept small)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(encode(state.model_copy(update={"reward_history": []})))
    return path


def memory_key(skill: str) -> str:
    return f"skills/{skill}/network"


class LearningSkill(Skill):
    params: ClassVar[type[Params]] = LearningParams
    outputs: ClassVar[dict[str, type[Message]]] = {"network": NetworkSummary, "learning": LearningStep}

    # hooks
    def network_params(self, seed: int) -> NetworkParams:
        raise NotImplementedError(f"skill {self.name!r} must implement network_params(seed)")

    # Called with the step's inputs as keywords, never positionally: the ``*_`` only lets a subclass
    # name its inputs (``observe(self, target)``), which mypy accepts against ``(*Any, **Any)``.
    def observe(self, *_: Any, **inputs: Any) -> Observation | None:
        raise NotImplementedError(f"skill {self.name!r} must implement observe(**inputs)")

    def command(self, values: FloatArray) -> Message:
        raise NotImplementedError(f"skill {self.name!r} must implement command(values)")

    def limits(self) -> FloatArray:
        """The largest magnitude of each action component that the actuator accepts."""
        raise NotImplementedError(f"skill {self.name!r} must implement limits()")

    # the loop
    def __init__(self) -> None:
        self.network: StochasticRBFNetwork | None = None
        self.origin = NetworkOrigin.NEW
        self.learning = True
        self._last_state: NetworkState | None = None

    @property
    def actuator(self) -> str:
        if len(self.actuators) != 1:
            raise SkillContractError(f"a LearningSkill commands one actuator; {self.name!r} declares "
                                     f"{sorted(self.actuators)}")
        return next(iter(self.actuators))

    def on_activate(self, params: Any) -> None:
        assert isinstance(params, LearningParams)
        state, self.origin = self._initial_state(params)
        network = (StochasticRBFNetwork.from_state(state) if state
                   else StochasticRBFNetwork(self.network_params(params.seed)))
        expected = self.network_params(params.seed)
        if (network.params.n_inputs, network.params.n_outputs) != (expected.n_inputs, expected.n_outputs):
            raise SkillContractError(
                f"the {self.origin.value} network of {self.name} maps {network.params.n_inputs} inputs to "
                f"{network.params.n_outputs} outputs, but {self.name} needs {expected.n_inputs} to "
                f"{expected.n_outputs}; delete {memory_key(self.name)} from long-term memory or activate with "
                "network=new")
        self.learning = params.learn
        self.network = network

    def _initial_state(self, params: LearningParams) -> tuple[NetworkState | None, NetworkOrigin]:
        if params.network is NetworkSource.REMEMBERED:
            remembered = self._memory_load()
            if remembered is not None:
                return remembered, NetworkOrigin.MEMORY
            if self._last_state is not None:
                return self._last_state, NetworkOrigin.PROCESS
        if params.network is not NetworkSource.NEW:
            shipped = load_shipped_weights(self.name)
            if shipped is not None:
                return shipped, NetworkOrigin.SHIPPED
        return None, NetworkOrigin.NEW

    def step(self, **inputs: Any) -> dict[str, Message] | None:
        network = self.network
        if network is None:
            raise SkillContractError(f"{self.name}.step() ran outside an activation")
        observation = self.observe(**inputs)
        if observation is None:
            return None
        reinforcement: float | None = None
        if self.learning:
            if observation.x is None:
                # Every action still waiting for its result led to losing the target.
                while network.pending:
                    reinforcement = 0.0
                    network.reinforce(reinforcement)
            elif network.pending > network.params.reward_delay:
                reinforcement = reward(observation.reward_error or 0.0, network.params.reward_k)
                network.reinforce(reinforcement)
        if observation.x is None:
            stop = np.zeros(network.params.n_outputs)
            return self._outputs(observation, reinforcement, stop, stop, network.sigma)
        action = network.act(observation.x, explore=self.learning, limits=self.limits())
        return self._outputs(observation, reinforcement, action.performed, action.recommended, action.sigma)

    def _outputs(self, observation: Observation, reinforcement: float | None, applied: FloatArray,
                 recommended: FloatArray, sigma: float) -> dict[str, Message]:
        assert self.network is not None
        record = LearningStep(
            skill=self.name, stamp=observation.stamp,
            observation=None if observation.x is None else [float(v) for v in observation.x],
            error=observation.error, reinforcement=reinforcement, action=[float(v) for v in applied],
            recommended=[float(v) for v in recommended], sigma=sigma, network_size=self.network.size,
            learning=self.learning)
        return {self.actuator: self.command(applied), "learning": record, "network": self.summary()}

    def summary(self) -> NetworkSummary:
        assert self.network is not None
        history = self.network.reward_history
        recent = history[-RECENT_REWARDS:]
        return NetworkSummary(skill=self.name, origin=self.origin, size=self.network.size, sigma=self.network.sigma,
                              rewards_kept=len(history), learning=self.learning, params=self.network.params,
                              recent_reward_mean=float(np.mean(recent)) if recent else None)

    def on_deactivate(self) -> None:
        network, self.network = self.network, None
        if network is None:
            return
        network.end_cycle()
        state = network.to_state()
        self._last_state = state
        if self.learning:
            self._memory_store(state)

    # long-term memory
    def _memory_load(self) -> NetworkState | None:
        try:
            return self.memory.load(memory_key(self.name), NetworkState, timeout=MEMORY_TIMEOUT_S)
        except (MemoryError_, RemoteError, RequestTimeout) as exc:
            log.warning("%s: long-term memory did not answer (%s); not using it", self.name, exc)
            return None

    def _memory_store(self, state: NetworkState) -> None:
        try:
            self.memory.store(memory_key(self.name), state, timeout=MEMORY_TIMEOUT_S)
        except (MemoryError_, RemoteError, RequestTimeout) as exc:
            log.warning("%s: the learned network is kept in this process only: %s", self.name, exc)
