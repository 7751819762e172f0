"""Online reinforcement learning of simple skills (Boada, Barber & Salichs 2002).

``network`` holds the reusable learner; ``kinematics`` is a kinematic stand-in
of the watch and orientation cycles, for unit tests only.
"""

from ad_arch.learning.network import (
    Action,
    Activated,
    GeneratorState,
    NetworkParams,
    NetworkState,
    StochasticRBFNetwork,
    orientation_network_params,
    reward,
    watch_network_params,
)

__all__ = [
    "Action",
    "Activated",
    "GeneratorState",
    "NetworkParams",
    "NetworkState",
    "StochasticRBFNetwork",
    "orientation_network_params",
    "reward",
    "watch_network_params",
]
