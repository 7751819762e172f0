"""Complex skills: the generic structure of Fig. 8 of the AD paper.

A :class:`ComplexSkill` claims its actuators before it activates any child. Its children
find the actuator held by their activator and leave their commands in their data objects;
the complex skill reads them and, per actuator, combines them with an explicit rule:

- :class:`WeightedSum` (output addition): the weighted sum of every fresh command, with a weight
  per child and, optionally, per channel;
- :class:`Priority` (arbitration, as twist_mux users know it): the freshest command of the
  highest-priority child wins.

A child's command older than the rule's ``timeout`` is left out. Every decision is published
as the data object ``fusion_<actuator>`` (:class:`schemas.composition.FusionDecision`): which
inputs were used, with which weight or priority, why the others were not, and the result.

Required children. A rule says per child whether it is required (every child of a
``WeightedSum`` unless marked ``required=False``; in a ``Priority`` only the children marked
``required=True``, and all of them together: when every input is gone). A required child is
lost when its activation ends (it failed, crashed or stopped responding: see the heartbeat in
:mod:`ad_arch.server.heartbeat`) or when, having commanded, it sends nothing for the rule's
``silence`` (default: twice the timeout). Then the combiner halts: it sends the stop command,
says why in its decision, and the complex skill ends failed naming the child (``watch stopped
responding (no command for 0.62 s)``), unless the rule names a ``fallback`` child, which then
goes on alone. Before that, while a required child's latest command is older than half the
timeout (:meth:`Combiner.late`), the complex skill holds every actuator it owns at the stop
command: it resumes if the child catches up, so a late command costs a brief stop, not the
activation.

The rule's ``timing`` says when the combination goes out: at the complex skill's rate, or also
on each child command (:class:`schemas.composition.FusionTiming`; bench/bench_proxy.py measures
both against a direct command).

The complex skill may contribute commands itself, under its own name: ``step`` returns them
for the actuators it owns, as any sensorimotor skill would.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping
from dataclasses import dataclass

from pydantic import Field, model_validator

from schemas import Message
from schemas.composition import (
    ChildLossCause,
    ChildPriority,
    ChildWeight,
    FusionDecision,
    FusionMethod,
    FusionTiming,
    InputUse,
)

from .actuation import command_channels, zero_command
from .errors import CompositionError
from .skill import Params, Skill


class WeightedSum(Params):
    """Output addition. A child's channel weight is its own entry for that channel, else its
    entry with ``channel=None``; a child with no entry may not command this actuator."""

    weights: list[ChildWeight] = Field(min_length=1)
    timeout: float = Field(default=0.3, gt=0.0)
    timing: FusionTiming = FusionTiming.RATE
    method: FusionMethod = FusionMethod.WEIGHTED_SUM
    # The child that goes on alone when a required child is lost (instead of failing).
    fallback: str | None = None
    # s of silence (after its first command) before a required child is lost; default: twice the timeout.
    silence: float | None = Field(default=None, gt=0.0)

    @property
    def silence_limit(self) -> float:
        return self.silence if self.silence is not None else 2.0 * self.timeout

    @model_validator(mode="after")
    def _no_duplicates(self) -> WeightedSum:
        seen: set[tuple[str, str | None]] = set()
        for entry in self.weights:
            pair = (entry.child, entry.channel)
            if pair in seen:
                where = "every channel" if entry.channel is None else f"channel {entry.channel!r}"
                raise ValueError(f"weight for child {entry.child!r} on {where} is given twice; give it once")
            seen.add(pair)
        _check_fallback(self.fallback, self.children())
        return self

    def children(self) -> set[str]:
        return {w.child for w in self.weights}

    def required(self, child: str) -> bool:
        entries = [w for w in self.weights if w.child == child]
        return bool(entries) and all(w.required for w in entries)

    def weight(self, child: str, channel: str) -> float | None:
        general = None
        for entry in self.weights:
            if entry.child == child:
                if entry.channel == channel:
                    return entry.weight
                if entry.channel is None:
                    general = entry.weight
        return general


class Priority(Params):
    """Arbitration: the highest priority with a fresh command wins; priorities are unique."""

    priorities: list[ChildPriority] = Field(min_length=1)
    timeout: float = Field(default=0.3, gt=0.0)
    timing: FusionTiming = FusionTiming.RATE
    method: FusionMethod = FusionMethod.PRIORITY
    # The child that goes on alone when a required child is lost (instead of failing).
    fallback: str | None = None
    # s of silence (after its first command) before a required child is lost; default: twice the timeout.
    silence: float | None = Field(default=None, gt=0.0)

    @property
    def silence_limit(self) -> float:
        return self.silence if self.silence is not None else 2.0 * self.timeout

    @model_validator(mode="after")
    def _unique(self) -> Priority:
        by_level: dict[int, str] = {}
        for entry in self.priorities:
            if entry.priority in by_level:
                raise ValueError(f"children {by_level[entry.priority]!r} and {entry.child!r} share priority "
                                 f"{entry.priority}; give each a distinct priority")
            by_level[entry.priority] = entry.child
        children = [p.child for p in self.priorities]
        if len(set(children)) != len(children):
            raise ValueError("a child is listed twice; give each child one priority")
        _check_fallback(self.fallback, self.children())
        return self

    def children(self) -> set[str]:
        return {p.child for p in self.priorities}

    def required(self, child: str) -> bool:
        return any(p.required for p in self.priorities if p.child == child)

    def priority(self, child: str) -> int | None:
        for entry in self.priorities:
            if entry.child == child:
                return entry.priority
        return None


Combination = WeightedSum | Priority


def _check_fallback(fallback: str | None, children: set[str]) -> None:
    if fallback is not None and fallback not in children:
        raise ValueError(f"fallback {fallback!r} is not a child of this rule; name one of {sorted(children)}")


@dataclass(frozen=True)
class ChildLoss:
    """A child a rule needed is gone: who, how, and the words for the report."""

    child: str
    cause: ChildLossCause
    reason: str


def check_combination(actuator: str, schema: type[Message], rule: Combination) -> None:
    """Channels must exist on the command; pydantic has already refused NaN and inf."""
    channels = command_channels(schema)
    if isinstance(rule, WeightedSum):
        for entry in rule.weights:
            if entry.channel is not None and entry.channel not in channels:
                raise CompositionError(
                    f"weight for child {entry.child!r} names channel {entry.channel!r}, which "
                    f"{schema.__name__} on actuator {actuator!r} does not have; channels: {channels}")


@dataclass
class _Command:
    message: Message
    received: float


@dataclass(frozen=True)
class Selection:
    """One combination: the command, and what went into it (for its FusionDecision)."""

    stamp: float
    command: Message
    # per child: how its latest command was used, its age, the command itself
    uses: dict[str, tuple[InputUse, float | None, Message | None]]
    winner: str | None
    fresh: bool
    # Required children found lost by this selection (each reported once), and whether the
    # combiner is halted (a required child lost, no fallback): its command is then the stop.
    losses: tuple[ChildLoss, ...] = ()
    halted: str | None = None


class Combiner:
    """Combines the latest commands for one actuator by one rule."""

    def __init__(self, actuator: str, schema: type[Message], rule: Combination, owner: str) -> None:
        check_combination(actuator, schema, rule)
        self.actuator = actuator
        self.schema = schema
        self.rule = rule
        self.owner = owner
        self.channels = command_channels(schema)
        self._latest: dict[str, _Command] = {}
        self._lock = threading.Lock()
        # child -> why it is lost; lost children are left out for good (this activation)
        self._lost: dict[str, str] = {}
        # children whose activation ended, required or not (a Priority's "all inputs gone")
        self._stopped: set[str] = set()
        self._halted: str | None = None
        self._children = sorted(rule.children())
        self._watched = [c for c in self._children if c != owner and rule.required(c)]
        # The rule's constants, worked out once: a child command's combination is a hot path
        # (bench/bench_proxy.py), and its decision repeats them on every command.
        self._validate = schema.__pydantic_validator__.validate_python
        self._weights: dict[str, list[tuple[str, float]]] = {}
        self._described_weights: dict[str, list[ChildWeight]] = {}
        self._priorities: dict[str, int] = {}
        if isinstance(rule, WeightedSum):
            for child in self._children:
                pairs = [(c, rule.weight(child, c) or 0.0) for c in self.channels]
                self._weights[child] = pairs
                self._described_weights[child] = [ChildWeight(child=child, channel=c, weight=w) for c, w in pairs]
        else:
            self._priorities = {child: rule.priority(child) or 0 for child in self._children}

    def allows(self, child: str) -> bool:
        return child in self.rule.children()

    @property
    def on_child_command(self) -> bool:
        """Whether each child command is combined and sent at once (not only at the rate)."""
        return self.rule.timing is FusionTiming.CHILD_COMMAND

    def offer(self, child: str, message: Message, now: float) -> None:
        with self._lock:
            self._latest[child] = _Command(message, now)

    def forget(self, child: str) -> None:
        with self._lock:
            self._latest.pop(child, None)

    def late(self, now: float) -> str | None:
        """A required child whose latest command is older than half the timeout, or None."""
        hold = self.rule.timeout / 2.0
        latest = self._latest
        for child in self._watched:
            entry = latest.get(child)
            if entry is not None and now - entry.received > hold and child not in self._lost:
                return f"{child} late (no command for {now - entry.received:.2f} s)"
        return None

    def feeds(self, child: str) -> bool:
        return child in self._children

    @property
    def halted(self) -> str | None:
        """Why the combiner only sends the stop command now, or None."""
        return self._halted

    def child_stopped(self, child: str, reason: str) -> ChildLoss | None:
        """The child's activation ended: its commands are dropped; the loss, if the rule needed it."""
        with self._lock:
            self._latest.pop(child, None)
            if child not in self._children or child in self._lost or child == self.owner:
                return None
            self._stopped.add(child)
            if self.rule.required(child):
                return self._lose(child, ChildLossCause.STOPPED, reason)
            return self._all_gone()

    def _lose(self, child: str, cause: ChildLossCause, reason: str) -> ChildLoss:
        """Lock held."""
        self._lost[child] = reason
        if self.rule.fallback is None or self.rule.fallback in self._lost:
            self._halted = self._halted or reason
        return ChildLoss(child, cause, reason)

    def _all_gone(self) -> ChildLoss | None:
        """A Priority whose every child (but the owner) has stopped; lock held."""
        if not isinstance(self.rule, Priority) or self._halted:
            return None
        others = [c for c in self._children if c != self.owner]
        if others and all(c in self._stopped or c in self._lost for c in others):
            reason = f"every input of {self.actuator!r} is gone ({', '.join(others)})"
            self._halted = reason
            return ChildLoss(",".join(others), ChildLossCause.ALL_INPUTS_GONE, reason)
        return None

    def combine(self, now: float) -> tuple[Message, FusionDecision]:
        selection = self.select(now)
        return selection.command, self.decision(selection)

    def select(self, now: float) -> Selection:
        """The combined command; :meth:`decision` describes it (apart, so that the command can go
        out before the description is built)."""
        losses: list[ChildLoss] = []
        with self._lock:
            latest = dict(self._latest)
            timeout = self.rule.timeout
            silence = self.rule.silence_limit
            for child in self._watched:
                entry = latest.get(child)
                if entry is not None and child not in self._lost and now - entry.received > silence:
                    losses.append(self._lose(child, ChildLossCause.SILENT,
                                             f"{child} stopped responding (no command for "
                                             f"{now - entry.received:.2f} s)"))
            lost = dict(self._lost)
            halted = self._halted
            alone = self.rule.fallback if lost and not halted else None
        uses: dict[str, tuple[InputUse, float | None, Message | None]] = {}
        fresh: dict[str, Message] = {}
        for child in self._children:
            entry = latest.get(child)
            if child in lost or (alone is not None and child not in (alone, self.owner)):
                uses[child] = (InputUse.LOST, None if entry is None else max(0.0, now - entry.received),
                               None if entry is None else entry.message)
                continue
            if entry is None:
                uses[child] = (InputUse.MISSING, None, None)
                continue
            age = max(0.0, now - entry.received)
            if age > timeout:
                uses[child] = (InputUse.STALE, age, entry.message)
            else:
                fresh[child] = entry.message
                uses[child] = (InputUse.USED, age, entry.message)
        winner: str | None = None
        if halted or not fresh:
            result = zero_command(self.schema, self.owner)
        elif isinstance(self.rule, WeightedSum):
            result = self._weighted(fresh)
        else:
            winner = max(fresh, key=self._priorities.__getitem__)
            result = fresh[winner]
            if getattr(result, "sender", None) != self.owner:
                result = result.model_copy(update={"sender": self.owner})
        return Selection(stamp=now, command=result, uses=uses, winner=winner, fresh=bool(fresh) and not halted,
                         losses=tuple(losses), halted=halted)

    def decision(self, selection: Selection) -> FusionDecision:
        # Built as one nested map and validated once: a model per channel value costs more than
        # the command it describes (bench/bench_proxy.py).
        inputs = [self._describe(child, use, age, command, selection.winner)
                  for child, (use, age, command) in selection.uses.items()]
        if selection.halted:
            detail = f"required child lost: {selection.halted}: stopping"
        elif selection.fresh:
            lost = [c for c, (use, _, _) in selection.uses.items() if use is InputUse.LOST]
            detail = f"going on with {self.rule.fallback} alone: {', '.join(lost)} lost" if lost else ""
        else:
            detail = "no fresh command from any child: stopping"
        decision: FusionDecision = _validate_decision({
            "actuator": self.actuator, "stamp": selection.stamp, "method": self.rule.method, "inputs": inputs,
            "result": self._values(selection.command), "winner": selection.winner, "detail": detail})
        return decision

    def _describe(self, child: str, use: InputUse, age: float | None, command: Message | None,
                  winner: str | None) -> dict[str, object]:
        if isinstance(self.rule, WeightedSum):
            return {"child": child, "use": use, "age": age, "command": self._values(command),
                    "weights": self._described_weights[child]}
        if use is InputUse.USED and child != winner:
            use = InputUse.OUTRANKED
        return {"child": child, "use": use, "age": age, "command": self._values(command),
                "priority": self._priorities[child]}

    def _values(self, command: Message | None) -> list[dict[str, object]]:
        if command is None:
            return []
        return [{"channel": c, "value": float(getattr(command, c))} for c in self.channels]

    def _weighted(self, fresh: Mapping[str, Message]) -> Message:
        totals: dict[str, object] = dict.fromkeys(self.channels, 0.0)
        for child, message in fresh.items():
            for channel, weight in self._weights[child]:
                totals[channel] += weight * float(getattr(message, channel))  # type: ignore[operator]
        bad = [c for c, v in totals.items() if not math.isfinite(v)]  # type: ignore[arg-type]
        if bad:
            raise CompositionError(f"weighted sum on {self.actuator!r} overflowed on {bad}")
        totals["sender"] = self.owner
        # Validated still: a schema's bounds on a channel hold for the sum as for any command.
        result: Message = self._validate(totals)
        return result


_validate_decision = FusionDecision.__pydantic_validator__.validate_python


class ComplexSkill(Skill):
    """A skill that owns actuators and combines its children's commands on them.

    Declare the actuators in ``actuators`` (claimed before any child is activated) and the
    rule per actuator by overriding :meth:`combination` (it sees the activation's parameters,
    so weights and priorities can be parameters). Activate children in ``on_activate``.
    """

    def combination(self, actuator: str, params: Params) -> Combination:
        rules = getattr(params, "combine", None)
        rule = rules.get(actuator) if isinstance(rules, Mapping) else None
        if isinstance(rule, (WeightedSum, Priority)):
            return rule
        raise CompositionError(
            f"complex skill {self.name!r} has no combination rule for actuator {actuator!r}; override "
            "combination() or give a `combine` parameter mapping actuator -> WeightedSum/Priority")
