"""ticker: counts at 20 Hz into a data object, with an event every few ticks (a protocol demo)."""

from __future__ import annotations

from pydantic import Field

from ad_arch import Level, Params, Skill, SkillKind, register
from schemas.demo import Count


class TickerParams(Params):
    increment: int = Field(default=1, ge=1)
    event_every: int = Field(default=5, ge=1, description="emit `tick` every N counts")
    limit: int | None = Field(default=None, ge=1, description="succeed once the count reaches this")
    fail_at: int | None = Field(default=None, ge=1, description="raise in step() at this count (fault drills)")


@register
class Ticker(Skill):
    name = "ticker"
    level = Level.AUTOMATIC
    kind = SkillKind.PERCEPTIVE
    params = TickerParams
    outputs = {"count": Count}
    events = {"tick": Count}
    rate_hz = 20.0

    def on_activate(self, params: TickerParams) -> None:
        self.config = params
        self.value = 0

    def step(self) -> Count:
        self.value += self.config.increment
        if self.config.fail_at is not None and self.value >= self.config.fail_at:
            raise RuntimeError(f"fault drill: fail_at={self.config.fail_at} reached")
        count = Count(value=self.value, stamp=self.now())
        if self.value % self.config.event_every == 0:
            self.emit("tick", count)
        if self.config.limit is not None and self.value >= self.config.limit:
            self.succeed(detail=f"reached {self.value}")
        return count
