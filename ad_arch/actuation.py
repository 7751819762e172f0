"""A skill's side of the actuator servers: claim, command, release (section 3.3 of the AD paper).

When a sensorimotor skill is activated it looks at who holds each actuator it commands (the
actuator's ``state``), then:

- a complex skill above it (its activator, or one of theirs): it leaves its commands in its
  own data object, where that complex skill reads and combines them;
- nobody: it claims the actuator and puts its commands on the actuator's ``cmd`` key;
- anyone else: the activation is refused, naming the holder.

Only a skill that may command an actuator needs to claim it: under the secure profile the
others may read its state but not claim it, so they cannot hold an actuator they cannot drive.

The skill's code is the same in every case; :class:`ActuatorLink` makes the choice.
"""

from __future__ import annotations

import contextlib
from typing import TypeVar

import zenoh

from schemas import Message, encode
from schemas.control import ActuatorMode, Requester
from schemas.robot import ActuatorClaim, ActuatorState, ClaimReply

from .delivery import Stream, declare_publisher
from .errors import ActuatorUnavailable, RemoteError
from .keys import KeyLayout
from .security.diagnostics import ACCESS_DENIED_HINT
from .wire import decode_sample_as, encoding_of, error_of

M = TypeVar("M", bound=Message)


def zero_command(schema: type[Message], sender: str) -> Message:
    """The stop command of an actuator: every float channel at zero."""
    values: dict[str, object] = {name: 0.0 for name, field in schema.model_fields.items()
                                 if field.annotation is float}
    return schema.model_validate({**values, "sender": sender})


def command_channels(schema: type[Message]) -> list[str]:
    return [name for name, field in schema.model_fields.items() if field.annotation is float]


class ActuatorLink:
    def __init__(self, session: zenoh.Session, keys: KeyLayout, owner: str, actuator: str,
                 schema: type[Message], *, liveliness_key: str | None = None) -> None:
        self.session = session
        self.keys = keys
        self.owner = owner
        # The token the actuator server frees the claim with: the skill's, or a user's client's.
        self.liveliness_key = liveliness_key or keys.alive_skill(owner)
        self.actuator = actuator
        self.schema = schema
        self.mode: ActuatorMode | None = None
        self.holder: str | None = None
        self._cmd = declare_publisher(session, keys.actuator(actuator, "cmd"), schema, Stream.COMMAND)

    def acquire(self, requester: Requester, chain: list[str], timeout: float = 2.0) -> None:
        """Find the complex skill above us that holds the actuator, or claim it."""
        above = [*chain, requester.name]
        holder = self._ask("state", None, ActuatorState, timeout).owner
        if holder is not None and holder in above:
            self.mode, self.holder = ActuatorMode.VIA_PARENT, holder
            return
        try:
            reply = self._claim(release=False, timeout=timeout)
        except ActuatorUnavailable as exc:
            raise ActuatorUnavailable(
                f"the server of actuator {self.actuator!r} told its state but not whether {self.owner!r} may "
                f"claim it: under the secure profile only the actuator's owners may (`ad certs --owner "
                f"{self.actuator}={self.owner}`), or {self.owner!r} must be activated by the complex skill that "
                f"holds it") from exc
        if reply.granted:
            self.mode, self.holder = ActuatorMode.DIRECT, self.owner
            return
        if reply.holder is not None and reply.holder in above:  # it claimed between our two questions
            self.mode, self.holder = ActuatorMode.VIA_PARENT, reply.holder
            return
        raise ActuatorUnavailable(
            f"actuator {self.actuator!r} is held by {reply.holder!r}, which did not activate "
            f"{self.owner!r}; deactivate {reply.holder!r} first, or have it activate {self.owner!r} "
            f"so it combines the commands ({reply.reason})")

    def take(self, timeout: float = 2.0) -> ClaimReply:
        """Claim the actuator for ``owner`` itself, whoever is above (a user's command): the reply
        says whether it was granted, and who holds it if not."""
        reply = self._claim(release=False, timeout=timeout)
        if reply.granted:
            self.mode, self.holder = ActuatorMode.DIRECT, self.owner
        return reply

    def _claim(self, *, release: bool, timeout: float) -> ClaimReply:
        claim = ActuatorClaim(owner=self.owner, liveliness_key=self.liveliness_key, release=release)
        return self._ask("claim", claim, ClaimReply, timeout)

    def _ask(self, part: str, request: Message | None, answer_type: type[M], timeout: float) -> M:
        key = self.keys.actuator(self.actuator, part)
        if request is None:
            answers = self.session.get(key, timeout=timeout)
        else:
            answers = self.session.get(key, payload=encode(request), encoding=encoding_of(type(request)),
                                       timeout=timeout)
        for answer in answers:
            if answer.ok is not None:
                return decode_sample_as(answer.ok, answer_type)
            err = error_of(answer.err)
            raise RemoteError(key, err.code, err.message)
        raise ActuatorUnavailable(
            f"no actuator server answers for {self.actuator!r} on robot {self.keys.robot!r}; start the robot's "
            f"servers (`ad sim`) or check AD_ROBOT ({ACCESS_DENIED_HINT})")

    def send(self, wire: bytes, attachment: bytes | None = None) -> None:
        """Send an encoded command (the caller also publishes the same bytes as its data object),
        with its provenance's attachment if it has one."""
        if self.mode is ActuatorMode.DIRECT:
            # Stamped when sent, so that the server can tell a command that waited on the way.
            self._cmd.put(wire, attachment=attachment, timestamp=self.session.new_timestamp())

    def release(self) -> None:
        """Stop the actuator and give the claim back (only if we hold it)."""
        if self.mode is ActuatorMode.DIRECT:
            self._cmd.put(encode(zero_command(self.schema, self.owner)), timestamp=self.session.new_timestamp())
            # The server gone or restarted holds no claim of ours any more.
            with contextlib.suppress(ActuatorUnavailable, RemoteError):
                self._claim(release=True, timeout=1.0)
        self.mode, self.holder = None, None

    def close(self) -> None:
        self._cmd.undeclare()
