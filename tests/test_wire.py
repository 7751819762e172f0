"""Typed subscribers: a sample that does not decode never reaches the callback as a value; a
sample's provenance rides in its attachment."""

import logging
import queue

from ad_arch.provenance import rejected_attachments, sent, subscribe_traced
from ad_arch.wire import SampleRejections, encode, encoding_of, subscribe_typed
from schemas.codec import DecodeError
from schemas.demo import Count
from schemas.provenance import HopEvent, Provenance

BAD = b"\xc1"  # never valid msgpack


def test_subscribe_typed_gives_decoded_messages_and_bad_samples_to_on_error(system):
    session = system.client.session
    key = system.keys.data("wire", "count")
    good: queue.Queue = queue.Queue()
    bad: queue.Queue = queue.Queue()
    sub = subscribe_typed(session, key, Count, lambda k, m: good.put((k, m)),
                          on_error=lambda k, exc: bad.put((k, exc)))
    try:
        session.put(key, BAD)
        session.put(key, encode(Count(value=3, stamp=0.0)), encoding=encoding_of(Count))
        bad_key, error = bad.get(timeout=5)
        assert bad_key == key and "msgpack" in str(error)
        got_key, message = good.get(timeout=5)
        assert got_key == key and message == Count(value=3, stamp=0.0)
        assert good.empty()
    finally:
        sub.undeclare()


def test_without_on_error_a_bad_sample_is_logged_once_per_key_and_counted(system, caplog):
    session = system.client.session
    key = system.keys.data("wire", "count")
    good: queue.Queue = queue.Queue()
    sub = subscribe_typed(session, key, Count, lambda k, m: good.put(m))
    try:
        with caplog.at_level(logging.WARNING, logger="ad.wire"):
            session.put(key, BAD)
            session.put(key, BAD)
            session.put(key, encode(Count(value=1, stamp=0.0)), encoding=encoding_of(Count))
            assert good.get(timeout=5) == Count(value=1, stamp=0.0)  # samples of one publisher arrive in order
        warnings = [r for r in caplog.records if r.name == "ad.wire" and key in r.getMessage()]
        assert len(warnings) == 1 and "rejected" in warnings[0].getMessage()
        assert good.empty()
    finally:
        sub.undeclare()


def test_sample_rejections_count_per_key():
    rejections = SampleRejections("test")
    rejections.reject("a", DecodeError("bad"))
    rejections.reject("a", DecodeError("bad"))
    rejections.reject("b", DecodeError("bad"))
    assert rejections.count("a") == 2 and rejections.count() == 3 and rejections.counts() == {"a": 2, "b": 1}


def test_client_subscribe_never_passes_a_decode_error_as_a_value(system):
    client = system.client
    key = system.keys.data("wire", "count")
    values: queue.Queue = queue.Queue()
    errors: queue.Queue = queue.Queue()
    sub = client.subscribe("wire/count", lambda k, v: values.put(v), on_error=lambda k, exc: errors.put(k))
    try:
        client.session.put(key, BAD, encoding=encoding_of(Count))
        client.session.put(key, encode(Count(value=2, stamp=0.0)), encoding=encoding_of(Count))
        assert errors.get(timeout=5) == key
        assert values.get(timeout=5) == Count(value=2, stamp=0.0)
        assert values.empty()
    finally:
        sub.undeclare()


def test_a_wildcard_subscription_names_each_sample_s_own_key(system):
    session = system.client.session
    good: queue.Queue = queue.Queue()
    bad: queue.Queue = queue.Queue()
    sub = subscribe_typed(session, system.keys.skill("wire") + "/data/*", Count, lambda k, m: good.put((k, m)),
                          on_error=lambda k, exc: bad.put(k))
    try:
        session.put(system.keys.data("wire", "bad"), BAD)
        session.put(system.keys.data("wire", "good"), encode(Count(value=4, stamp=0.0)), encoding=encoding_of(Count))
        assert bad.get(timeout=5) == system.keys.data("wire", "bad")
        assert good.get(timeout=5) == (system.keys.data("wire", "good"), Count(value=4, stamp=0.0))
    finally:
        sub.undeclare()


def test_a_sample_s_provenance_arrives_stamped_and_a_bad_attachment_leaves_the_sample_valid(system):
    session = system.client.session
    key = system.keys.data("wire", "traced")
    got: queue.Queue = queue.Queue()
    sub = subscribe_traced(session, key, Count, lambda k, m, p: got.put((m, p)), node="reader",
                           on_error=lambda k, exc: got.put(exc))
    frame = Provenance(frame=7, render_started=1.0, rendered=2.0)
    before = rejected_attachments()
    try:
        payload = encode(Count(value=1, stamp=0.0))
        session.put(key, payload, encoding=encoding_of(Count), attachment=sent(frame, "writer"))
        session.put(key, payload, encoding=encoding_of(Count), attachment=BAD)
        message, provenance = got.get(timeout=5)
        assert message == Count(value=1, stamp=0.0) and provenance.frame == 7
        assert [(h.node, h.event) for h in provenance.hops] == [("writer", HopEvent.SENT),
                                                                ("reader", HopEvent.RECEIVED)]
        message, provenance = got.get(timeout=5)
        assert message == Count(value=1, stamp=0.0) and provenance is None
        assert rejected_attachments() == before + 1
    finally:
        sub.undeclare()
