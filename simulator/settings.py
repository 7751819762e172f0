"""What one simulator process is asked to do: the world, the mode, the rates and the watchdog."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ad_arch.errors import ConfigError
from schemas.sim import SensorRates, SimMode
from simulator.schedule import RateSchedule
from simulator.world import SimConfig

DEFAULT_WATCHDOG_S = 0.2
MAX_WATCHDOG_S = 60.0
DEFAULT_REFLEX_TIMEOUT_S = 0.15
MAX_REFLEX_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class SimSettings:
    world: SimConfig = field(default_factory=SimConfig)
    mode: SimMode = SimMode.REALTIME
    rates: SensorRates = field(default_factory=SensorRates)
    # Seconds without a valid command before a moving actuator is stopped: wall seconds in
    # realtime mode, simulated seconds in fast and lockstep modes.
    watchdog_timeout: float = DEFAULT_WATCHDOG_S
    # Seconds a reflex override lasts after its last command, on the watchdog's clock: while
    # reflex commands keep coming within it they win over the owner's.
    reflex_timeout: float = DEFAULT_REFLEX_TIMEOUT_S
    start_paused: bool = False

    def __post_init__(self) -> None:
        timeout = self.watchdog_timeout
        if not isinstance(timeout, (int, float)) or not math.isfinite(timeout) or not 0.0 < timeout <= MAX_WATCHDOG_S:
            raise ConfigError(
                f"watchdog timeout {timeout!r} s: use a number of seconds in (0, {MAX_WATCHDOG_S:g}] "
                f"(--watchdog; default {DEFAULT_WATCHDOG_S})")
        reflex = self.reflex_timeout
        reflex_ok = isinstance(reflex, (int, float)) and math.isfinite(reflex) and 0.0 < reflex <= MAX_REFLEX_TIMEOUT_S
        if not reflex_ok:
            raise ConfigError(
                f"reflex timeout {reflex!r} s: use a number of seconds in (0, {MAX_REFLEX_TIMEOUT_S:g}] "
                f"(--reflex-timeout; default {DEFAULT_REFLEX_TIMEOUT_S})")
        if self.start_paused and self.mode is SimMode.LOCKSTEP:
            raise ConfigError("--paused has no meaning in lockstep mode, which advances only through "
                              "sim/ctl/step; drop --paused or use --mode realtime/fast")
        try:
            RateSchedule(self.rates.model_dump(), self.world.timestep)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None

    @property
    def watchdog_clock(self) -> str:
        """Realtime commands come paced by the wall clock; the other modes run on sim time."""
        return "wall" if self.mode is SimMode.REALTIME else "sim"
