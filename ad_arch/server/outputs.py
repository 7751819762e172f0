"""A skill's data objects: a publication per output, each answering ``get`` with its latest value,
and where the skill's actuator commands go (its actuator links and reflex keys)."""

from __future__ import annotations

from collections.abc import Callable, Mapping

import zenoh

from schemas import Message, encode
from schemas.composition import FusionDecision
from schemas.provenance import Provenance

from ..actuation import ActuatorLink
from ..contract import validate_step_result
from ..delivery import Publishing, Stream, declare_publisher
from ..frames import FramePublisher, is_frame_schema
from ..keys import KeyLayout
from ..provenance import with_sent
from ..skill import Skill
from ..wire import refuse_payload, reply, reply_error
from .activation import Undeclarable
from .local_bus import LocalBus


class DataObjects:
    """The outputs, actuator commands (and a complex skill's ``fusion_<actuator>``) as data objects."""

    def __init__(self, session: zenoh.Session, keys: KeyLayout, skill_cls: type[Skill], *, is_complex: bool,
                 declared: list[Undeclarable], bus: LocalBus | None = None) -> None:
        name = self._skill = skill_cls.name
        self._bus = bus
        self._keys: dict[str, str] = {}
        self._session = session
        self.links: dict[str, ActuatorLink] = {}
        self._reflex_pubs: dict[str, Publishing] = {}
        self._publishers: dict[str, Publishing] = {}
        self._frame_publishers: dict[str, FramePublisher] = {}  # frames: in shared memory on this host
        self._latest: dict[str, Message] = {}
        self._step_outputs: dict[str, type[Message]] = {
            **skill_cls.outputs, **skill_cls.actuators, **skill_cls.overrides}
        # One output: step's message is checked by its type alone (the common case, on the hot path).
        self._single_output: str | None = None
        self._single_output_schema: type[Message] | None = None
        if len(self._step_outputs) == 1:
            self._single_output, self._single_output_schema = next(iter(self._step_outputs.items()))
        data_objects = dict(skill_cls.outputs)
        for actuator, schema in skill_cls.overrides.items():
            data_objects[actuator] = schema
            self._reflex_pubs[actuator] = declare_publisher(
                session, keys.actuator(actuator, "reflex"), schema, Stream.COMMAND)
        for actuator, schema in skill_cls.actuators.items():
            data_objects[actuator] = schema
            self.links[actuator] = ActuatorLink(session, keys, name, actuator, schema)
            if is_complex:
                data_objects[f"fusion_{actuator}"] = FusionDecision
        for out, schema in data_objects.items():
            key = self._keys[out] = keys.data(name, out)
            if is_frame_schema(schema) and bus is None:
                self._frame_publishers[out] = FramePublisher(session, key, schema)
                declared.append(self._frame_publishers[out])
            else:
                self._publishers[out] = declare_publisher(session, key, schema, Stream.DATA_OBJECT)
            declared.append(session.declare_queryable(key, self._latest_replier(out, key), complete=True))

    def _latest_replier(self, out: str, key: str) -> Callable[[zenoh.Query], None]:
        def on_query(query: zenoh.Query) -> None:
            if refuse_payload(query, f"data object {key}"):
                return
            value = self._latest.get(out)
            if value is None:
                reply_error(query, "no_value",
                            f"skill {self._skill!r} has not published {out!r} yet; activate it "
                            f"(`ad activate {self._skill}`) or subscribe to wait for the first value")
            else:
                reply(query, key, value)
        return on_query

    def validate(self, result: object) -> Mapping[str, Message]:
        """What ``step`` returned, as ``{output: message}``; a SkillContractError if it is not that."""
        declared = self._step_outputs
        if result is None:
            return {}
        if type(result) is self._single_output_schema:  # the common case, without the checks below
            return {self._single_output: result}  # type: ignore[dict-item]  # its type is that Message schema
        return validate_step_result(self._skill, declared, result)

    def send(self, outputs: Mapping[str, Message], provenance: Provenance | None = None) -> None:
        """Publish the outputs; actuator commands also go to the actuator (or reflex) key first. With
        a ``provenance`` (what they descend from), each carries it, stamped as sent now. In a skill
        host, the siblings subscribed to an output get it next, in process (.local_bus)."""
        bus = self._bus
        stamped = None if provenance is None else with_sent(provenance, self._skill)
        attachment = None if stamped is None else encode(stamped)
        for out, message in outputs.items():
            frames = self._frame_publishers.get(out)
            if frames is not None:
                self._latest[out] = message
                frames.put(message, attachment=attachment)  # type: ignore[arg-type]  # a frame output's are frames
                continue
            link = self.links.get(out)
            reflex = self._reflex_pubs.get(out)
            wire: bytes | None = None
            if link is not None or reflex is not None:
                if getattr(message, "sender", None) != self._skill:
                    # A combination is already the skill's own: no copy on the proxy's hot path.
                    message = message.model_copy(update={"sender": self._skill})
                wire = encode(message)
                if link is not None:
                    link.send(wire, attachment)
                if reflex is not None:
                    reflex.put(wire, attachment=attachment, timestamp=self._session.new_timestamp())
            self._latest[out] = message
            if bus is not None:
                bus.publish(self._skill, self._keys[out], message, stamped)
            self._publishers[out].put(encode(message) if wire is None else wire, attachment=attachment)

    def release_actuators(self) -> None:
        """Stop and give back every actuator this skill claimed."""
        for link in self.links.values():
            link.release()
