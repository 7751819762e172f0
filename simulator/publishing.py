"""What the simulator publishes: sensors, clock, ground truth, actuator states and sim events.

Every output is put on its key and kept as the latest value, which its queryable answers
(``ad get``): ``sensors/<name>`` (the table of ``simulator.sensors``), ``sim/clock``,
``sim/truth`` and ``actuators/<name>/state``. Sim events go on ``sim/events/<name>``, reliably.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh

from ad_arch.delivery import Publishing, Stream, declare_publisher
from ad_arch.frames import FramePublisher, is_frame_schema
from ad_arch.keys import KeyLayout
from ad_arch.provenance import sent
from ad_arch.wire import encoding_of, payload_bytes, reply, reply_error
from schemas import Message, encode
from schemas.control import Event
from schemas.provenance import Provenance
from schemas.robot import ActuatorState, GroundTruth, SimClock
from schemas.sim import SIM_EVENT_PAYLOADS, LatencyReport
from simulator import messages
from simulator.actuators import ACTUATORS
from simulator.sensors import SENSORS, SensorSampler, sensor
from simulator.timeline import Timeline
from simulator.world import SimWorld

log = logging.getLogger("ad.sim")

ACTUATOR_STATE = "actuator_state"  # the rate schedule's name for every actuator's state


@dataclass(frozen=True)
class Output:
    key: str
    schema: type[Message]
    sample: Callable[[SimWorld, float], Message]


class SimPublishing:
    """The publishers and latest values of the simulator's outputs.

    ``clock`` makes the SimClock at a stamp; ``actuator_state`` an actuator's ActuatorState now.
    """

    def __init__(self, keys: KeyLayout, timeline: Timeline, clock: Callable[[float], SimClock],
                 actuator_state: Callable[[str], ActuatorState], latency: Callable[[], LatencyReport]) -> None:
        self._keys = keys
        self._latency = latency
        self._timeline = timeline
        self._actuator_state = actuator_state
        self._sensors = SensorSampler()
        self._rendered = frozenset(name for name, spec in SENSORS.items() if spec.rendered)
        self.outputs: dict[str, Output] = {
            name: Output(keys.sensor(name), spec.schema, self._sensor_sample(name)) for name, spec in SENSORS.items()
        }
        self.outputs["clock"] = Output(keys.sim_clock(), SimClock, lambda _, stamp: clock(stamp))
        self.outputs["truth"] = Output(keys.sim_truth(), GroundTruth, messages.ground_truth)
        self._latest: dict[str, bytes | Message] = {}  # a frame is kept as it is, encoded when asked for
        # A rendered sensor's latest sample: the frame it is, when its render began and ended.
        self._provenance: dict[str, Provenance] = {}
        self._event_seq = 0
        self._publishers: dict[str, Publishing] = {}
        # The camera: in a shared-memory ring for readers on this host, inline for the rest (ad_arch.frames).
        self._frames: dict[str, FramePublisher] = {}
        self._declared: list[Any] = []

    def _sensor_sample(self, name: str) -> Callable[[SimWorld, float], Message]:
        if not sensor(name).rendered:
            return lambda world, stamp: self._sensors.sample(world, name, stamp)

        def rendered(world: SimWorld, stamp: float) -> Message:
            started = time.time()
            message = self._sensors.sample(world, name, stamp)
            self._provenance[name] = Provenance(frame=self._sensors.count(name), render_started=started,
                                                rendered=time.time())
            return message
        return rendered

    # ------------------------------------------------------------------ declaring

    def declare(self, session: zenoh.Session) -> None:
        keys = self._keys
        for name, output in self.outputs.items():
            schema = output.schema
            if is_frame_schema(schema):
                self._frames[name] = FramePublisher(session, output.key, schema)
            else:
                self._publishers[name] = declare_publisher(session, output.key, schema, Stream.SENSOR)
            self._declared.append(session.declare_queryable(output.key, self._latest_replier(name), complete=True))
        self._publishers["latency"] = declare_publisher(session, keys.sim_latency(), LatencyReport, Stream.SENSOR)
        self._declared.append(session.declare_queryable(keys.sim_latency(), self._latency_replier(), complete=True))
        for event in SIM_EVENT_PAYLOADS:
            self._publishers[f"event:{event}"] = declare_publisher(session, keys.sim_event(event), Event, Stream.EVENT)
        for actuator in ACTUATORS:
            state_key = keys.actuator(actuator, "state")
            self._publishers[f"state:{actuator}"] = declare_publisher(session, state_key, ActuatorState, Stream.SENSOR)
            self._declared.append(session.declare_queryable(state_key, self._state_replier(actuator), complete=True))

    def undeclare(self) -> None:
        for entity in [*reversed(self._declared), *self._frames.values(), *self._publishers.values()]:
            try:
                entity.undeclare()
            except Exception:  # zenoh raises its own error type when the entity is already gone
                log.debug("undeclaring %s failed", entity, exc_info=True)
        self._declared.clear()
        self._frames.clear()
        self._publishers.clear()

    # ------------------------------------------------------------------ sampling and publishing

    def sample(self, world: SimWorld, names: list[str]) -> list[tuple[str, Message]]:
        """The outputs ``names`` now (``actuator_state``: every actuator's), stamped with sim time."""
        stamp = self._timeline.time
        samples: list[tuple[str, Message]] = [(name, self.outputs[name].sample(world, stamp))
                                              for name in names if name != ACTUATOR_STATE]
        if ACTUATOR_STATE in names:
            samples.extend((f"state:{a}", self._actuator_state(a)) for a in ACTUATORS)
        return samples

    def split_rendered(self, samples: list[tuple[str, Message]]) -> tuple[list[tuple[str, Message]],
                                                                           list[tuple[str, Message]]]:
        """``samples`` as (the rendered sensors' frames, the rest), each in its order."""
        return ([s for s in samples if s[0] in self._rendered],
                [s for s in samples if s[0] not in self._rendered])

    def publish(self, samples: list[tuple[str, Message]]) -> None:
        for name, message in samples:
            # A frame carries its provenance; what descends from it carries it on (ad_arch.provenance).
            attachment = sent(self._provenance.pop(name, None), "sim")
            frames = self._frames.get(name)
            if frames is not None:
                frames.put(message, attachment=attachment)  # type: ignore[arg-type]  # a frame output samples frames
                self._latest[name] = message  # encoded when asked for
                continue
            payload = encode(message)
            self._publishers[name].put(payload, attachment=attachment)
            self._latest[name] = payload

    def publish_latency(self, report: LatencyReport) -> None:
        payload = encode(report)
        self._publishers["latency"].put(payload)

    def publish_all(self, world: SimWorld) -> None:
        self.publish(self.sample(world, [*self.outputs, ACTUATOR_STATE]))

    def publish_states(self, *actuators: str) -> None:
        self.publish([(f"state:{a}", self._actuator_state(a)) for a in (actuators or ACTUATORS)])

    def emit(self, event: str, payload: Message) -> None:
        self._event_seq += 1
        message = Event(name=event, source="sim", seq=self._event_seq, stamp=self._timeline.time, payload=payload)
        self._publishers[f"event:{event}"].put(encode(message))

    # ------------------------------------------------------------------ answering get

    def _latest_replier(self, name: str) -> Callable[[zenoh.Query], None]:
        key = self.outputs[name].key

        def on_query(query: zenoh.Query) -> None:
            if payload_bytes(query.payload):
                reply_error(query, "bad_request", f"{key} answers its latest value and takes no payload (got "
                            f"{len(payload_bytes(query.payload))} bytes); send an empty query (`ad get`)")
                return
            latest = self._latest.get(name)
            if latest is None:
                reply_error(query, "no_value", f"{key} is off (its rate is 0) or has not been published yet")
                return
            payload = latest if isinstance(latest, bytes) else encode(latest)
            query.reply(key, payload, encoding=encoding_of(self.outputs[name].schema))
        return on_query

    def _latency_replier(self) -> Callable[[zenoh.Query], None]:
        key = self._keys.sim_latency()

        def on_query(query: zenoh.Query) -> None:
            if payload_bytes(query.payload):
                reply_error(query, "bad_request", f"{key} takes no payload; send an empty query (`ad get`)")
                return
            # The figures as they stand now, not the last publication (up to a second old, and the
            # last one of a run may come before its last commands).
            report = self._latency()
            if not report.paths:
                reply_error(query, "no_value", f"{key} has no figures yet: no command descending from a camera "
                            "frame has taken effect (activate a skill that reads the camera)")
                return
            query.reply(key, encode(report), encoding=encoding_of(LatencyReport))
        return on_query

    def _state_replier(self, actuator: str) -> Callable[[zenoh.Query], None]:
        key = self._keys.actuator(actuator, "state")

        def on_query(query: zenoh.Query) -> None:
            if payload_bytes(query.payload):
                reply_error(query, "bad_request", f"{key} takes no payload; send an empty query (`ad get`)")
                return
            reply(query, key, self._actuator_state(actuator))
        return on_query
