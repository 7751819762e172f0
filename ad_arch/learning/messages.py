"""Data objects of the learning skills: one record per step, and a summary of the network."""

from __future__ import annotations

import enum

from pydantic import Field

from schemas import Message

from .network import NetworkParams


class NetworkSource(str, enum.Enum):
    """Where an activation takes its network from."""

    REMEMBERED = "remembered"  # long-term memory, else this process's last one, else shipped, else new
    SHIPPED = "shipped"  # the weights shipped in skills/weights/, else new
    NEW = "new"  # a new network from the activation's seed


class NetworkOrigin(str, enum.Enum):
    """Where this activation's network actually came from."""

    MEMORY = "memory"
    PROCESS = "process"  # long-term memory was unreachable: the network this process last used
    SHIPPED = "shipped"
    NEW = "new"


class LearningStep(Message):
    """What a learning skill did at one step: reinforce the last action, then act.

    ``error`` is the skill's error (eq. 11 in px for watch, eq. 12 in rad for orientation);
    ``reinforcement`` is eq. 10's reward given to the previous action from this observation
    (None when no action was waiting for one, or the skill is not learning). ``action`` is what
    was sent, in the action's units, after limiting it to the actuator's range;
    ``recommended`` is the network's output before exploration (eq. 3), ``sigma`` the
    exploration standard deviation used (eq. 4). With ``observation`` None the target was not
    seen: the skill sent a stop and the previous action got reinforcement 0.
    """

    skill: str
    stamp: float  # the stamp of the sensor sample this step observed
    observation: list[float] | None
    error: float | None
    reinforcement: float | None = Field(default=None, ge=0.0, le=1.0)
    action: list[float]
    recommended: list[float]
    sigma: float = Field(ge=0.0)
    network_size: int = Field(ge=0)
    learning: bool


class NetworkSummary(Message):
    """The network as a data object: its size, its exploration and how it has been rewarded."""

    skill: str
    origin: NetworkOrigin
    size: int = Field(ge=0)
    sigma: float = Field(ge=0.0)  # of the latest action, in the action's units
    rewards_kept: int = Field(ge=0)  # reinforcements in the history (capped at params.reward_history_length)
    recent_reward_mean: float | None = None  # over the last 100 reinforcements
    learning: bool
    params: NetworkParams
