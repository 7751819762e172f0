"""The skill protocol end to end: a router and skills as real processes, driven over zenoh."""

import json
import queue
import signal
import subprocess
import time

import msgpack
import pytest

from ad_arch.client import Client
from ad_arch.errors import ActivationRefused, RemoteError, SkillNotFound
from ad_arch.testing import ad_command
from schemas.control import (
    Ack,
    ActivationRequest,
    DeactivationRequest,
    Event,
    EventRegistration,
    Level,
    Requester,
    SkillState,
)
from schemas.demo import Count


@pytest.fixture
def demo(system):
    system.start_skill("ticker")
    system.start_skill("tally")
    return system


def run_ad(system, *args, check=True):
    result = subprocess.run(ad_command(*args), env={**__import__("os").environ, **system.env},
                            capture_output=True, text=True, timeout=60)
    if check:
        assert result.returncode == 0, result.stderr
    return result


def test_discovery_with_ad_list(demo):
    listed = json.loads(run_ad(demo, "list", "--json").stdout)
    by_name = {s["skill"]: s for s in listed}
    assert set(by_name) == {"ticker", "tally"}
    assert by_name["tally"]["level"] == "deliberative"
    assert by_name["ticker"]["outputs"][0]["key"] == demo.keys.data("ticker", "count")
    table = run_ad(demo, "list").stdout
    assert "ticker" in table and "automatic" in table


def test_activation_with_parameters_data_flow_and_final_report(demo):
    handle = demo.client.activate("tally", {"target": 6, "increment": 2})
    reports = list(handle.reports(timeout=5))
    final = reports[-1]
    assert final.final and final.state is SkillState.SUCCEEDED
    assert final.error == 0.0 and "counted to 6" in final.detail
    assert [r.progress for r in reports if r.progress is not None][-1] == 1.0
    # tally activated ticker (data flow), and released it when it finished.
    assert demo.client.status("ticker").state is SkillState.IDLE
    seen = demo.client.get_as("tally/seen", Count)
    assert seen.value == 6


def test_data_get_subscribe_and_deactivation(demo):
    samples: queue.Queue = queue.Queue()
    sub = demo.client.subscribe("ticker/count", lambda key, value: samples.put((key, value)))
    handle = demo.client.activate("ticker", {"increment": 3})
    key, first = samples.get(timeout=5)
    assert key == demo.keys.data("ticker", "count") and isinstance(first, Count) and first.value % 3 == 0
    latest = demo.client.get_as("ticker/count", Count)
    assert latest.value >= first.value
    final = handle.deactivate()
    assert final.final and final.state is SkillState.IDLE and "deactivated by" in final.detail
    assert handle.wait(timeout=1) == final
    sub.undeclare()
    cli = run_ad(demo, "get", "ticker/count", "--json")
    assert json.loads(cli.stdout)["value"] >= latest.value


def test_events_reach_registered_listeners(demo):
    events: queue.Queue = queue.Queue()
    subscription = demo.client.events("ticker", events.put)
    assert demo.client.requester.name in demo.client.status("ticker").listeners
    handle = demo.client.activate("ticker", {"event_every": 2, "limit": 4})
    first: Event = events.get(timeout=5)
    second: Event = events.get(timeout=5)
    assert (first.name, first.source) == ("tick", "ticker")
    assert isinstance(first.payload, Count) and first.payload.value == 2
    assert second.seq == first.seq + 1
    assert handle.wait(timeout=5).state is SkillState.SUCCEEDED
    subscription.close()
    assert demo.client.requester.name not in demo.client.status("ticker").listeners


def test_reactivation_by_the_holder_reparameterises_and_others_are_refused(demo):
    handle = demo.client.activate("ticker", {"increment": 1})
    again = demo.client.activate("ticker", {"increment": 5})
    assert again.reparameterised and again.activation_id == handle.activation_id
    assert demo.client.status("ticker").params["increment"] == 5
    with Client.connect(demo.options) as other, \
            pytest.raises(ActivationRefused, match=f"activated by '{demo.client.requester.name}'"):
        other.activate("ticker")
    handle.deactivate()


def test_unknown_skill_gets_suggestions(demo):
    with pytest.raises(SkillNotFound, match="Did you mean 'tally'"):
        demo.client.activate("talley", timeout=1.0)
    result = run_ad(demo, "status", "tickr", check=False)
    assert result.returncode == 3 and "Did you mean 'ticker'" in result.stderr  # 3: nothing answered


def test_lower_level_activation_is_refused_with_the_reason(demo):
    with Client.connect(demo.options, requester=Requester(name="watch", level=Level.AUTOMATIC)) as automatic:
        with pytest.raises(ActivationRefused, match="automatic skill 'watch' may not activate deliberative skill"):
            automatic.activate("tally")
        handle = automatic.activate("ticker")  # same level is fine
        handle.deactivate()


def test_a_registered_skills_name_with_another_level_is_refused(demo):
    posing = Requester(name="watch", level=Level.DELIBERATIVE)  # watch is an automatic skill
    with Client.connect(demo.options, requester=posing) as client, \
            pytest.raises(ActivationRefused, match="'watch' is a registered automatic skill but declared level "
                                                   "deliberative"):
        client.activate("tally")
    assert demo.client.status("tally").state is SkillState.IDLE


def test_parameter_violating_the_schema_names_the_field(demo):
    with pytest.raises(ActivationRefused, match=r"target: Input should be greater than or equal to 1"):
        demo.client.activate("tally", {"target": 0})
    with pytest.raises(ActivationRefused, match=r"colour: Extra inputs are not permitted"):
        demo.client.activate("tally", {"colour": "red"})
    with pytest.raises(ActivationRefused,
                       match=r"increment: Input should be a finite number|increment: Input should be a valid integer"):
        demo.client.activate("tally", {"increment": float("nan")})


@pytest.mark.parametrize("op", ["activate", "deactivate", "listeners", "status"])
def test_malformed_msgpack_gets_an_error_reply_and_the_skill_keeps_serving(demo, op):
    key = demo.keys.ctl("tally", op) if op == "status" else demo.keys.ctl("tally", op, "fuzzer")
    for garbage in (b"\xc1\xc1\xc1", msgpack.packb([1, 2, 3]), msgpack.packb({"requester": 5})):
        replies = list(demo.client.session.get(key, payload=garbage, timeout=2))
        assert len(replies) == 1 and replies[0].err is not None
        message = msgpack.unpackb(replies[0].err.payload.to_bytes())["message"]
        assert message and ("msgpack" in message or "invalid" in message or "payload" in message)
    assert demo.client.status("tally").state is SkillState.IDLE


@pytest.mark.parametrize("op", ["activate", "deactivate", "listeners"])
def test_a_request_for_someone_other_than_the_caller_in_its_key_is_refused(demo, op):
    impostor = Client(demo.client.session, demo.robot,
                      requester=Requester(name="tally-impostor", level=Level.AUTOMATIC))
    message = {"activate": ActivationRequest(requester=Requester(name="navigate", level=Level.DELIBERATIVE),
                                             activation_id="x", params={}),
               "deactivate": DeactivationRequest(requester=Requester(name="navigate", level=Level.DELIBERATIVE)),
               "listeners": EventRegistration(listener="navigate", subscribe=True)}[op]
    with pytest.raises(RemoteError, match=r"'navigate' is not the caller 'tally-impostor'.*ctl/<operation>/navigate"):
        impostor.query(demo.keys.ctl("tally", op, "tally-impostor"), message, Ack, timeout=2)
    status = demo.client.status("tally")
    assert status.state is SkillState.IDLE and "navigate" not in status.listeners


def test_data_object_query_with_a_payload_is_refused(demo):
    with pytest.raises(RemoteError, match="takes no payload"):
        demo.client.query(demo.keys.data("ticker", "count"), Count(value=1, stamp=0.0), Count, timeout=2)


def test_exception_in_step_fails_the_skill_and_it_keeps_answering(demo):
    handle = demo.client.activate("ticker", {"fail_at": 3})
    final = handle.wait(timeout=5)
    assert final.state is SkillState.FAILED
    assert "step raised RuntimeError: fault drill" in final.detail
    status = demo.client.status("ticker")
    assert status.state is SkillState.FAILED and status.last_report == final
    again = demo.client.activate("ticker", {"limit": 2})
    assert again.wait(timeout=5).state is SkillState.SUCCEEDED


def test_second_process_with_the_same_name_is_refused(demo):
    duplicate = demo.start("ticker-again", ad_command("run", "ticker"))
    assert duplicate.wait(timeout=30) == 2
    assert "already running" in duplicate.log_tail()


def test_sigkill_of_a_skill_gives_its_activator_a_failed_report_from_its_lost_token(demo):
    # The 100 ms target is timed by bench/bench_hop.py (crash report); here: the report comes from
    # the liveliness token's loss, long before zenoh's 10 s lease would expire.
    handle = demo.client.activate("tally", {"target": 10_000})
    assert handle.next_report(timeout=5).state is SkillState.ACTIVE
    demo.processes["tally"].signal(signal.SIGKILL)
    final = handle.wait(timeout=2)
    assert final.final and final.state is SkillState.FAILED and "was lost" in final.detail


def test_cli_activate_wait_and_events(demo):
    events = subprocess.Popen(ad_command("events", "ticker", "--count", "1", "--json"),
                              env={**__import__("os").environ, **demo.env}, stdout=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 10
        while "user-" not in " ".join(demo.client.status("ticker").listeners):
            assert time.monotonic() < deadline, "ad events never registered"
            time.sleep(0.02)  # readiness-ok: polls the listener list with a deadline
        result = run_ad(demo, "activate", "tally", "target=5", "--wait", "--json")
        lines = [json.loads(line) for line in result.stdout.splitlines()]
        assert lines[-1]["state"] == "succeeded" and lines[-1]["final"]
        out, _ = events.communicate(timeout=10)
        assert json.loads(out.splitlines()[0])["name"] == "tick"
    finally:
        events.kill()


def test_a_reactivated_producer_s_old_value_is_not_taken_as_new(demo):
    assert demo.client.activate("tally", {"target": 8}).wait(timeout=10).state is SkillState.SUCCEEDED
    # ticker's data object still holds 8 from that run; tally activates ticker afresh, so it must count again
    reports = list(demo.client.activate("tally", {"target": 5}).reports(timeout=10))
    assert reports[-1].state is SkillState.SUCCEEDED and reports[-1].detail == "counted to 5"
    assert next(r.error for r in reports if r.error is not None) == 4.0
