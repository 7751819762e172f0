"""`ad activate` against a real skill process: it follows to the final report, Ctrl-C deactivates,
--detach leaves the activation running under the user's name until `ad deactivate`."""

import json
import os
import signal
import subprocess

import pytest

from ad_arch.client import Client, detached_user_name
from ad_arch.errors import ActivationRefused
from ad_arch.testing import System, ad_command
from schemas.control import Level, Requester, SkillState


@pytest.fixture(scope="module")
def idle_ticker(tmp_path_factory):
    with System(log_dir=tmp_path_factory.mktemp("logs")) as system:
        system.start_skill("ticker")
        yield system


def ad(system: System, *args: str) -> subprocess.CompletedProcess[str]:
    result = subprocess.run(ad_command(*args), capture_output=True, text=True, timeout=60,
                            env={**os.environ, **system.env})
    assert "Traceback" not in result.stderr, result.stderr
    return result


def test_activate_follows_to_the_final_report_and_exits_with_its_outcome(idle_ticker):
    succeeded = ad(idle_ticker, "activate", "ticker", "limit=5", "--json")
    assert succeeded.returncode == 0, succeeded.stderr
    reports = [json.loads(line) for line in succeeded.stdout.splitlines()]
    assert reports[0]["state"] == "active" and reports[-1]["state"] == "succeeded" and reports[-1]["final"]
    failed = ad(idle_ticker, "activate", "ticker", "fail_at=3")
    assert failed.returncode == 1, failed.stderr
    assert failed.stdout.splitlines()[-1].startswith("[ticker] failed (final)")
    assert "fail_at=3" in failed.stdout


def test_ctrl_c_deactivates_the_followed_skill(idle_ticker):
    with subprocess.Popen(ad_command("activate", "ticker", "--json"), stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True, env={**os.environ, **idle_ticker.env},
                          start_new_session=True) as follower:
        assert follower.stdout is not None
        try:
            first = json.loads(follower.stdout.readline())  # the skill's report: it is active
            assert first["state"] == "active"
            follower.send_signal(signal.SIGINT)
            out, err = follower.communicate(timeout=30)
        finally:
            if follower.poll() is None:
                os.killpg(follower.pid, signal.SIGKILL)
    assert follower.returncode == 130, err
    final = json.loads(out.splitlines()[-1])
    assert final["final"] and final["state"] == "idle" and "Ctrl-C" in final["detail"]
    assert final["activation_id"] == first["activation_id"]
    assert idle_ticker.client.status("ticker").state is not SkillState.ACTIVE


def test_a_detached_activation_outlives_the_command_until_ad_deactivate(idle_ticker):
    name = detached_user_name()
    started = ad(idle_ticker, "activate", "ticker", "--detach", "--json")
    assert started.returncode == 0, started.stderr
    assert json.loads(started.stdout)["activated_by"] == name
    idle_ticker.wait_gone(idle_ticker.keys.alive_client(name))  # the command and its token are gone
    listed = ad(idle_ticker, "list", "--json")
    ticker = next(s for s in json.loads(listed.stdout) if s["skill"] == "ticker")
    assert (ticker["state"], ticker["activated_by"], ticker["detached"]) == ("active", name, True)
    assert "(detached)" in ad(idle_ticker, "list").stdout
    assert json.loads(ad(idle_ticker, "status", "ticker", "--json").stdout)["detached"] is True
    refused = ad(idle_ticker, "activate", "ticker")
    assert refused.returncode == 1 and "ad deactivate ticker" in refused.stderr
    ended = ad(idle_ticker, "deactivate", "ticker", "--json")
    assert ended.returncode == 0, ended.stderr
    final = json.loads(ended.stdout)
    assert final["final"] and final["state"] == "idle" and "deactivated by" in final["detail"]
    status = idle_ticker.client.status("ticker")
    assert status.state is not SkillState.ACTIVE and not status.detached


def test_a_skill_may_not_detach_what_it_activates(idle_ticker):
    as_skill = Client(idle_ticker.client.session, idle_ticker.robot,
                      requester=Requester(name="tally", level=Level.DELIBERATIVE))
    with as_skill, pytest.raises(ActivationRefused, match="may not detach"):
        as_skill.activate("ticker", {}, detach=True)
