"""The online-learning network of Boada, Barber & Salichs (2002), section 6.

An RBF input layer with dynamic node allocation feeds linear stochastic output
units; the weights learn from a real reinforcement in [0, 1] received after
every action, by comparing it with the reinforcement the same RBF nodes got the
last time they were active (no value function is estimated).

Units. Inputs must be normalised by the caller so that ``sigma_rbf`` means
something: for watch, the target's pixel offset from the image centre divided
by half the image width (both axes, so distances stay isotropic and inputs lie
in [-1, 1]); for orientation, the body-turret angle divided by pi/2 rad.
Outputs, weights, ``beta``, ``sigma_action_*`` and ``initial_weight_scale`` are
in the units of the action: rad/s for pan/tilt rates and for the body's angular
velocity (``beta`` is rad/s per unit of reward change, the eligibility being
dimensionless). ``reward_k`` is per squared unit of the error the caller passes
to ``reward``.

Readings of the printed equations
---------------------------------
Eq. 6 as printed divides the trace by the sum of the traces over the outputs,
``mu_kj / sum_l mu_lj``. With one output that ratio is always 1 and with two it
changes sign and blows up when the traces cancel, so the update loses the
direction in which the exploration moved the action and the network never
learns (on the kinematic stand-in: no seed out of 20 learned watch or
orientation, at beta 1.0 or 0.01). We drop the normalisation: ``dw_kj = beta * (r_j(t) - r_j(t-1)) *
mu_kj``. The trace keeps the sign of the exploration noise and the activation
``in_j`` of the node, so the update is a reinforcement-comparison policy
gradient (the reward change is positive when the perturbed action did better
than the last action taken from the same nodes) and it is shared among the
nodes in proportion to their activation. Normalising by the magnitude sum
``sum_l |mu_lj|`` would also keep the direction, but it cancels ``in_j``, so a
node on the edge of its receptive field would get as large a step as the node
at the input; measured on the kinematic stand-in it learned no faster (same
cycles to learn, slightly more steps to centre).
The update of eq. 6 uses the trace after eq. 8 has added the eligibility of the
action being reinforced: the reinforcement that arrives after action t is its
result, and with the trace before eq. 8 action t would only ever be credited
with the result of action t + 1.

Eq. 9 as printed says ``r_kj(t) = r_ext(t) if in_k = 0``, with the output index
on the input activation and a condition that would update the nodes which are
*not* active. The text beside it and Fig. 10 say the opposite: "only the
activated nodes will update its reinforcement value". We read it as: a node
``j`` is activated when its raw activation ``i_j`` is at least ``a_min`` (the
same receptive field that decides node allocation, so after ``act`` at least one
node is always activated); an activated node takes ``r_j = r_ext`` and the
others keep their last value, so their reward change and their weight update
are zero. The reinforcement does not depend on the output ``k``, so one value
is kept per node. A node's first reinforcement has nothing to be compared with
and changes no weight. Node rewards persist across cycles.

Which nodes are activated has two readings (``NetworkParams.activated``). With
``receptive_field`` (above) a node is activated up to the allocation radius from
its centre, 0.25 normalised units (40 px) for watch, about the distance the
target moves in one saturated step: the node on the paper's start is still
activated after the first action, and its next cycle compares its first action
with that later, nearer situation, and every node on the path compares
consecutive steps. The reward change is then mostly the progress between two
situations, whatever the exploration did, and times the unit-scale eligibility
of eq. 7 it makes the weights random-walk (watch, seed 104 after 10 cycles:
the start node's pan weight -0.25 rad/s where -1.5 is needed, at an experience of
29, so at sigma 0.09 rad/s). With ``nearest`` only the node with the highest activation is
activated: the input layer "discretizes the input space" and the text
compares "the action result with the last action result performed in the same
state", the state being the region the situation falls in. The start node then
compares a cycle's first action with the previous cycle's first action, the
comparison the paper describes; watch uses it.

Eq. 7's final action is the action performed. The skills' actuators take rates
up to a limit, and ``act`` (given ``limits``) credits the exploration that was
performed: ``clip(final) - clip(recommended)``. Beyond the limit a change of the
final action changes nothing, and crediting it lets a saturated node's weight
random-walk beyond the limit, where through eq. 2 it still pulls the actions of
its neighbours.

Delayed reinforcement. Eq. 10's reinforcement "after the action is performed"
must see the action's effect. For watch the next observation does (the turret
moves the image directly). For orientation it does not: the body's rotation
moves the target in the image, watch turns the turret back at its next step,
and only then does the turret angle, eq. 12's error, change; the observation
after an action reflects the action before it. ``reward_delay`` (1 for
orientation) makes ``reinforce`` credit the action that many steps older: up to
``reward_delay + 1`` actions wait in order, the oldest is reinforced. Measured
through the MuJoCo pipeline, without it orientation's greedy cycles took about
twice the steps (median 35 against 16 at beta 3) and often settled off by
0.05 rad.

Exploration. ``sigma`` decreases per node "as the system learns a suitable
action for each situation": every node accumulates experience (the sum of its
normalised activations over the reinforcements it received while activated) and
its sigma decays from ``sigma_action_initial`` towards ``sigma_action_min`` as
``exp(-experience / sigma_decay_experience)``. The sigma of an action is the
activation-weighted mean of the nodes' sigmas, so a well-practised situation is
exploited while a new one (a new node) is explored at up to the initial
sigma, which helps the network learn from new starts without disturbing what it
already does well. A schedule tied to the running reward was rejected because
the reward measures the situation (a target far from the centre gives a low
reward however good the action), not how well the action has been learned.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass
from typing import Annotated, Self

import numpy as np
from numpy.typing import NDArray
from pydantic import Field, model_validator

from schemas import Message

FloatArray = NDArray[np.float64]

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
PositiveFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]


class Activated(str, enum.Enum):
    """The nodes that eq. 9 counts as *activated* for a perceived situation."""

    RECEPTIVE_FIELD = "receptive_field"
    """every node whose raw activation is at least a_min"""
    NEAREST = "nearest"
    """the node with the highest activation: the region of the discretised input space the
    situation is in"""


class NetworkParams(Message):
    """Everything that configures a network; see the module docstring for units."""

    n_inputs: Annotated[int, Field(ge=1)]
    n_outputs: Annotated[int, Field(ge=1)]
    beta: PositiveFloat
    """Learning rate of eq. 6, in action units per unit of reward change."""
    nu: Annotated[float, Field(ge=0.0, lt=1.0, allow_inf_nan=False)]
    """Decay of the eligibility trace, eq. 8 (1 is excluded: the trace would
    never take in a new eligibility)."""
    sigma_rbf: PositiveFloat
    """Width of the RBF nodes, eq. 1, in normalised input units."""
    a_min: Annotated[float, Field(gt=0.0, lt=1.0, allow_inf_nan=False)]
    """A node is allocated when every activation is below this; it is also the
    activation from which a node counts as activated (eq. 9)."""
    sigma_action_initial: PositiveFloat
    """Exploration standard deviation of a new node, in action units."""
    sigma_action_min: PositiveFloat
    """Exploration standard deviation of a fully practised node."""
    sigma_decay_experience: PositiveFloat = 20.0
    """Experience (activation-weighted reinforcements) over which the excess of a
    node's sigma over ``sigma_action_min`` falls by a factor e."""
    initial_weight_scale: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = 0.01
    """Half-width of the uniform distribution of a new node's weights."""
    reward_k: PositiveFloat
    """k of eq. 10 for this skill, in 1 / (error unit)^2; used by callers."""
    reward_history_length: Annotated[int, Field(ge=1)] = 10_000
    """How many of the latest reinforcements ``reward_history`` keeps."""
    reward_delay: Annotated[int, Field(ge=0, le=10)] = 0
    """Actions taken after an action before its reinforcement arrives: 0 when an action's
    effect shows in the next observation; see the module docstring."""
    activated: Activated = Activated.RECEPTIVE_FIELD
    """Which nodes eq. 9 counts as activated (the module docstring has both readings)."""
    seed: Annotated[int, Field(ge=0)]

    @model_validator(mode="after")
    def _sigma_min_not_above_initial(self) -> Self:
        if self.sigma_action_min > self.sigma_action_initial:
            raise ValueError(
                f"sigma_action_min ({self.sigma_action_min}) must not exceed "
                f"sigma_action_initial ({self.sigma_action_initial})"
            )
        return self


class GeneratorState(Message):
    """The PCG64 state of the network's generator; the 128-bit integers are hex
    strings because msgpack only packs 64-bit integers."""

    state: Annotated[str, Field(pattern="^[0-9a-f]+$")]
    inc: Annotated[str, Field(pattern="^[0-9a-f]+$")]
    has_uint32: int
    uinteger: int


class NetworkState(Message):
    """A network as plain lists, a message for long-term memory (``MemoryClient.store``).

    Per-node lists are in allocation order. A pending action (``act`` without
    its ``reinforce``) is not part of the state.
    """

    params: NetworkParams
    centres: list[list[FiniteFloat]]
    weights: list[list[FiniteFloat]]
    """One row per node, one column per output."""
    traces: list[list[FiniteFloat]]
    node_rewards: list[FiniteFloat | None]
    """The last reinforcement of each node; None until it has had one."""
    node_experience: list[Annotated[float, Field(ge=0.0, allow_inf_nan=False)]]
    reward_history: list[FiniteFloat]
    generator: GeneratorState

    @model_validator(mode="after")
    def _shapes_agree(self) -> Self:
        n_nodes = len(self.centres)
        per_node = {
            "weights": len(self.weights),
            "traces": len(self.traces),
            "node_rewards": len(self.node_rewards),
            "node_experience": len(self.node_experience),
        }
        for name, length in per_node.items():
            if length != n_nodes:
                raise ValueError(f"{name} has {length} rows but centres has {n_nodes}")
        if len(self.reward_history) > self.params.reward_history_length:
            raise ValueError(
                f"reward_history has {len(self.reward_history)} values, more than "
                f"params.reward_history_length ({self.params.reward_history_length})"
            )
        for row in self.centres:
            if len(row) != self.params.n_inputs:
                raise ValueError(
                    f"a centre has {len(row)} coordinates, n_inputs is {self.params.n_inputs}"
                )
        for name, rows in (("weights", self.weights), ("traces", self.traces)):
            for row in rows:
                if len(row) != self.params.n_outputs:
                    raise ValueError(
                        f"a row of {name} has {len(row)} values, "
                        f"n_outputs is {self.params.n_outputs}"
                    )
        return self


@dataclass(frozen=True, eq=False)
class Action:
    """What ``act`` chose, in action units: the final action of eq. 4, the network's
    recommendation (eq. 3), the exploration standard deviation used, and the action performed
    (the final one within the actuator's ``limits``; the final one without limits)."""

    final: FloatArray
    recommended: FloatArray
    sigma: float
    performed: FloatArray


@dataclass(frozen=True, eq=False)
class _PendingAction:
    action: Action
    performed_recommendation: FloatArray
    activations: FloatArray
    normalised_activations: FloatArray


def reward(error: float, k: float) -> float:
    """External reinforcement of eq. 10, ``exp(-k * error^2 / 2)``, in (0, 1].

    ``error`` is the skill's error (eq. 11 or 12) in whatever unit ``k`` is
    expressed for.
    """
    if not math.isfinite(error):
        raise ValueError(f"error must be finite, got {error!r}")
    if not (math.isfinite(k) and k > 0.0):
        raise ValueError(f"k must be finite and positive, got {k!r}")
    return math.exp(-k * error * error / 2.0)


class StochasticRBFNetwork:
    """RBF input layer with dynamic allocation and linear stochastic outputs.

    Call ``act`` with each perceived situation, apply ``Action.final``, then
    call ``reinforce`` with the reinforcement of the result; call ``end_cycle``
    between learning cycles.
    """

    def __init__(self, params: NetworkParams) -> None:
        self._params = params
        self._rng = np.random.default_rng(params.seed)
        self._centres: FloatArray = np.empty((0, params.n_inputs))
        self._weights: FloatArray = np.empty((0, params.n_outputs))
        self._traces: FloatArray = np.empty((0, params.n_outputs))
        self._node_rewards: FloatArray = np.empty(0)
        self._node_has_reward: NDArray[np.bool_] = np.empty(0, dtype=bool)
        self._node_experience: FloatArray = np.empty(0)
        self._reward_history: deque[float] = deque(maxlen=params.reward_history_length)
        self._pending: deque[_PendingAction] = deque(maxlen=params.reward_delay + 1)
        self._last_sigma = params.sigma_action_initial

    @property
    def params(self) -> NetworkParams:
        return self._params

    @property
    def size(self) -> int:
        """Number of RBF nodes allocated so far."""
        return int(self._centres.shape[0])

    @property
    def sigma(self) -> float:
        """The exploration standard deviation of the latest ``act``
        (``sigma_action_initial`` before the first one)."""
        return self._last_sigma

    @property
    def pending(self) -> int:
        """Actions waiting for their reinforcement."""
        return len(self._pending)

    @property
    def reward_history(self) -> tuple[float, ...]:
        """The latest reinforcements, oldest first."""
        return tuple(self._reward_history)

    @property
    def centres(self) -> FloatArray:
        """The node centres, one row per node (a copy)."""
        return self._centres.copy()

    def activations(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Raw (eq. 1) and normalised (eq. 2) activations of the existing nodes
        for ``x``; allocates nothing. The normalised ones are all zero when
        ``x`` is so far from every node that every activation underflows."""
        x = self._checked_input(x)
        raw = self._raw_activations(x)
        total = float(raw.sum())
        normalised = raw / total if total > 0.0 else np.zeros_like(raw)
        return raw, normalised

    def act(self, x: FloatArray, explore: bool = True, limits: FloatArray | None = None) -> Action:
        """Choose an action for the normalised input ``x`` (eqs. 1-4).

        Allocates a node centred on ``x`` when every activation is below
        ``a_min``, also when not exploring, because without it the
        normalisation of eq. 2 is undefined far from every node. With
        ``explore=False`` the final action is the recommended one. ``limits``
        is the largest magnitude of each component the actuator performs: the
        performed action is the final one within them, and eq. 7 credits the
        exploration that was performed (see the module docstring). Up to
        ``reward_delay + 1`` actions wait for their reinforcement, oldest
        first; beyond that the oldest, never reinforced, is forgotten.
        """
        x = self._checked_input(x)
        raw = self._raw_activations(x)
        if raw.size == 0 or float(raw.max()) < self._params.a_min:
            self._allocate_node(x)
            raw = self._raw_activations(x)
        normalised = raw / raw.sum()
        recommended = normalised @ self._weights
        sigma = float(normalised @ self._node_sigmas())
        final = self._rng.normal(recommended, sigma) if explore else recommended.copy()
        if limits is None:
            performed, performed_recommendation = final.copy(), recommended.copy()
        else:
            bound = np.abs(np.asarray(limits, dtype=float))
            if bound.shape != recommended.shape:
                raise ValueError(f"limits must have shape {recommended.shape}, got shape {bound.shape}")
            performed, performed_recommendation = np.clip(final, -bound, bound), np.clip(recommended, -bound, bound)
        for array in (recommended, final, performed):
            array.flags.writeable = False
        action = Action(final=final, recommended=recommended, sigma=sigma, performed=performed)
        self._pending.append(_PendingAction(action, performed_recommendation, raw, normalised))
        self._last_sigma = sigma
        return action

    def reinforce(self, reinforcement: float) -> None:
        """Learn from the reinforcement in [0, 1] of the latest ``act`` (eqs. 5-9)."""
        if not (math.isfinite(reinforcement) and 0.0 <= reinforcement <= 1.0):
            raise ValueError(f"reinforcement must be finite and in [0, 1], got {reinforcement!r}")
        if not self._pending:
            raise RuntimeError("reinforce() needs a preceding act(); each act() takes one reinforce()")
        pending = self._pending.popleft()
        action = pending.action
        missing = self.size - pending.activations.size  # nodes allocated since that action: inactive for it
        activations = np.pad(pending.activations, (0, missing))
        normalised_activations = np.pad(pending.normalised_activations, (0, missing))
        # eq. 7, of the performed exploration: beyond the actuator's limit a change of the final
        # action changes nothing, so it must not be credited
        exploration = action.performed - pending.performed_recommendation
        eligibility = np.outer(normalised_activations, exploration / action.sigma)
        # eq. 8
        self._traces = self._params.nu * self._traces + (1.0 - self._params.nu) * eligibility
        # eq. 9: see the module docstring for the reading of its condition
        if self._params.activated is Activated.NEAREST:
            activated = np.zeros(self.size, dtype=bool)
            activated[int(np.argmax(activations))] = True
        else:
            activated = activations >= self._params.a_min
        reward_change = np.zeros(self.size)
        compared = activated & self._node_has_reward
        reward_change[compared] = reinforcement - self._node_rewards[compared]
        self._node_rewards[activated] = reinforcement
        self._node_has_reward[activated] = True
        # eqs. 5-6 without the printed normalisation: see the module docstring
        self._weights += self._params.beta * reward_change[:, np.newaxis] * self._traces
        self._node_experience[activated] += normalised_activations[activated]
        self._reward_history.append(reinforcement)

    def end_cycle(self) -> None:
        """Forget the traces and any pending action: the first action of the
        next cycle is not a consequence of the last ones of this cycle."""
        self._traces = np.zeros_like(self._traces)
        self._pending.clear()

    def to_state(self) -> NetworkState:
        generator_state = self._rng.bit_generator.state
        return NetworkState(
            params=self._params,
            centres=self._centres.tolist(),
            weights=self._weights.tolist(),
            traces=self._traces.tolist(),
            node_rewards=[
                float(value) if has else None
                for value, has in zip(self._node_rewards, self._node_has_reward, strict=True)
            ],
            node_experience=self._node_experience.tolist(),
            reward_history=list(self._reward_history),
            generator=GeneratorState(
                state=format(generator_state["state"]["state"], "x"),
                inc=format(generator_state["state"]["inc"], "x"),
                has_uint32=generator_state["has_uint32"],
                uinteger=generator_state["uinteger"],
            ),
        )

    @classmethod
    def from_state(cls, state: NetworkState) -> StochasticRBFNetwork:
        network = cls(state.params)
        n_nodes = len(state.centres)
        network._centres = np.array(state.centres, dtype=float).reshape(
            n_nodes, state.params.n_inputs
        )
        network._weights = np.array(state.weights, dtype=float).reshape(
            n_nodes, state.params.n_outputs
        )
        network._traces = np.array(state.traces, dtype=float).reshape(
            n_nodes, state.params.n_outputs
        )
        network._node_has_reward = np.array([r is not None for r in state.node_rewards], dtype=bool)
        network._node_rewards = np.array(
            [0.0 if r is None else r for r in state.node_rewards], dtype=float
        )
        network._node_experience = np.array(state.node_experience, dtype=float)
        network._reward_history.extend(state.reward_history)
        network._rng.bit_generator.state = {
            "bit_generator": "PCG64",
            "state": {"state": int(state.generator.state, 16), "inc": int(state.generator.inc, 16)},
            "has_uint32": state.generator.has_uint32,
            "uinteger": state.generator.uinteger,
        }
        return network

    def _checked_input(self, x: FloatArray) -> FloatArray:
        array = np.asarray(x, dtype=float)
        if array.shape != (self._params.n_inputs,):
            raise ValueError(
                f"input must have shape ({self._params.n_inputs},), got shape {array.shape}"
            )
        if not np.all(np.isfinite(array)):
            raise ValueError(f"input must be finite, got {array.tolist()}")
        return array

    def _raw_activations(self, x: FloatArray) -> FloatArray:
        squared_distances = np.sum((self._centres - x) ** 2, axis=1)
        activations: FloatArray = np.exp(-squared_distances / self._params.sigma_rbf**2)
        return activations

    def _node_sigmas(self) -> FloatArray:
        params = self._params
        decay = np.exp(-self._node_experience / params.sigma_decay_experience)
        return params.sigma_action_min + (
            params.sigma_action_initial - params.sigma_action_min
        ) * decay

    def _allocate_node(self, centre: FloatArray) -> None:
        scale = self._params.initial_weight_scale
        new_weights = self._rng.uniform(-scale, scale, size=(1, self._params.n_outputs))
        self._centres = np.vstack([self._centres, centre])
        self._weights = np.vstack([self._weights, new_weights])
        self._traces = np.vstack([self._traces, np.zeros((1, self._params.n_outputs))])
        self._node_rewards = np.append(self._node_rewards, 0.0)
        self._node_has_reward = np.append(self._node_has_reward, False)
        self._node_experience = np.append(self._node_experience, 0.0)


def watch_network_params(seed: int) -> NetworkParams:
    """Watch: normalised (x, y) pixel offset -> (pan, tilt) rate in rad/s.

    The paper's nu = 0.3, sigma_rbf = 0.2 and a_min = 0.2. Changed, measured through the
    MuJoCo pipeline (bench/bench_learning.py):

    - beta = 3.0 rad/s instead of 0.01: in rad/s, 0.01 moves a weight by at most about
      0.01 rad/s a step while the rates that centre the target are about 1.5 rad/s (saturated
      far from the centre); with 1.0 greedy cycles still took 6-10 steps after 12 cycles (the
      P controller: 3), 3.0 learns by cycle 4 (median), 8 and more made the weights wander
      (most seeds never settled).
    - reward_k = 8 per (half width)^2, i.e. 8 / 160^2 px^-2 at 320 px: eq. 10 is flat at its
      top, and with 4 the reward hardly changed within 20 px of the centre, so the target
      settled 10-15 px off it; 12 and 16 left too little gradient at the paper's start.
    - sigma_action_initial = 0.8 rad/s and sigma_decay_experience = 10: wide exploration
      where the network is new, quickly narrowed where it is practised (the centre, where the
      target must stay within 10 px).
    - activated = nearest (eq. 9, module docstring): with every node of the receptive field
      activated, consecutive steps compared different situations and the weights drifted.
      beta = 4.0 (was 3.0) with it: the nearest node alone learns at each step, so each node
      takes fewer updates.
    """
    return NetworkParams(
        n_inputs=2,
        n_outputs=2,
        beta=4.0,
        nu=0.3,
        sigma_rbf=0.2,
        a_min=0.2,
        sigma_action_initial=0.8,
        sigma_action_min=0.05,
        sigma_decay_experience=10.0,
        reward_k=8.0,
        reward_history_length=2000,
        activated=Activated.NEAREST,
        seed=seed,
    )


def orientation_network_params(seed: int) -> NetworkParams:
    """Orientation: body-turret angle / (pi/2 rad) -> body angular velocity in rad/s.

    The paper's nu = 0.3, sigma_rbf = 0.1 and a_min = 0.2; reward_k = 4 rad^-2 (0.47 at the
    start's -0.61 rad). Changed, measured through the MuJoCo pipeline:

    - reward_delay = 1: the turret angle shows a body rotation one step late (module
      docstring);
    - beta = 2.0 rad/s instead of the paper's 1.0: learned by cycle 3 (median) against 6, and
      3.0 let the weight of the start's node drift to the wrong sign in some seeds;
    - sigma_decay_experience = 40: the few nodes between the start and alignment otherwise
      stop exploring before their weights reach the useful rates;
    - sigma_action_initial = 0.8 rad/s (was 0.5): eq. 7 divides the exploration by sigma, so
      the part of a weight change that is signal grows with sigma while the part that comes
      from the reward changing with the situation does not; at 0.5 the nodes near the start
      took more than 4 cycles to reach the saturated rate in 1 seed in 10.
    """
    return NetworkParams(
        n_inputs=1,
        n_outputs=1,
        beta=2.0,
        nu=0.3,
        sigma_rbf=0.1,
        a_min=0.2,
        sigma_action_initial=0.8,
        sigma_action_min=0.05,
        sigma_decay_experience=40.0,
        reward_k=4.0,
        reward_delay=1,
        reward_history_length=2000,
        seed=seed,
    )
