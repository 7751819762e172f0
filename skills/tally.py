"""tally: a deliberative demo skill that activates ticker (data flow) and waits for a target count."""

from __future__ import annotations

from pydantic import Field

from ad_arch import Level, Outcome, Params, Skill, SkillKind, SkillState, from_skill, register
from schemas.demo import Count
from skills.ticker import TickerParams


class TallyParams(Params):
    target: int = Field(default=10, ge=1, description="succeed when ticker's count reaches this")
    increment: int = Field(default=1, ge=1)


@register
class Tally(Skill):
    name = "tally"
    level = Level.DELIBERATIVE
    kind = SkillKind.DELIBERATIVE
    params = TallyParams
    inputs = {"count": from_skill("ticker", "count", Count, trigger=True)}
    outputs = {"seen": Count}
    trigger = "count"

    def on_activate(self, params: TallyParams) -> None:
        self.target = params.target
        self.last = 0
        self.activate("ticker", TickerParams(increment=params.increment))

    def step(self, count: Count | None) -> Count | None:
        if count is None:
            return None
        self.last = count.value
        self.report(progress=min(1.0, count.value / self.target), error=float(self.target - count.value))
        if count.value >= self.target:
            self.succeed(error=float(count.value - self.target), detail=f"counted to {count.value}")
        return Count(value=count.value, stamp=self.now())

    def on_deactivate(self) -> Outcome:
        return Outcome(SkillState.IDLE, error=float(self.target - self.last), detail=f"stopped at {self.last}")
