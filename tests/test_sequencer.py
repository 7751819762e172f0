"""Declarative sequences over real skill processes (no robot needed: the demo skills)."""

import pytest

from ad_arch.errors import ActivationRefused
from schemas.control import SkillState


@pytest.fixture
def demo(system):
    for skill in ("ticker", "tally", "sequencer", "deliberative_sequencer"):
        system.start_skill(skill)
    return system


def test_success_path_runs_steps_in_order(demo):
    steps = [
        {"name": "count", "skills": [{"skill": "ticker", "params": {"limit": 3}}], "on_success": "again"},
        {"name": "again", "skills": [{"skill": "ticker", "params": {"limit": 2}}], "on_success": "succeed"},
    ]
    reports = list(demo.client.activate("sequencer", {"steps": steps}).reports(timeout=10))
    assert reports[-1].state is SkillState.SUCCEEDED
    details = " ".join(r.detail for r in reports)
    assert details.index("step 'count'") < details.index("step 'again'")
    assert demo.client.status("ticker").state is SkillState.SUCCEEDED


def test_an_automatic_sequencer_cannot_drive_a_deliberative_skill(demo):
    steps = [
        {"name": "count", "skills": [{"skill": "ticker", "params": {"limit": 2}}], "on_success": "tally"},
        {"name": "tally", "skills": [{"skill": "tally", "params": {"target": 2}}], "on_success": "succeed"},
    ]
    final = demo.client.activate("sequencer", {"steps": steps}).wait(timeout=10)
    assert final.state is SkillState.FAILED
    assert "cannot enter step 'tally'" in final.detail and "may not activate deliberative skill" in final.detail


def test_failure_goes_to_the_fallback(demo):
    steps = [
        {"name": "risky", "skills": [{"skill": "ticker", "params": {"fail_at": 2}}], "on_failure": "fallback"},
        {"name": "fallback", "skills": [{"skill": "ticker", "params": {"limit": 1}}], "on_success": "fail"},
    ]
    final = demo.client.activate("sequencer", {"steps": steps}).wait(timeout=10)
    assert final.state is SkillState.FAILED
    assert "step 'fallback'" in final.detail


def test_an_event_leaves_the_step(demo):
    steps = [
        {"name": "wait", "skills": [{"skill": "ticker", "params": {"event_every": 3}}], "on_success": "fail",
         "on_event": [{"skill": "ticker", "event": "tick", "goto": "succeed"}]},
    ]
    final = demo.client.activate("sequencer", {"steps": steps}).wait(timeout=10)
    assert final.state is SkillState.SUCCEEDED and "event" in final.detail
    assert demo.client.status("ticker").state is SkillState.IDLE  # deactivated on leaving


def test_timeouts_and_bad_sequences(demo):
    slow = [{"name": "slow", "skills": [{"skill": "ticker"}], "timeout": 0.3, "on_timeout": "fail",
             "on_success": "succeed"}]
    final = demo.client.activate("sequencer", {"steps": slow}).wait(timeout=10)
    assert final.state is SkillState.FAILED and "timeout after 0.3s" in final.detail
    with pytest.raises(ActivationRefused, match=r"goes to unknown \['nowhere'\]"):
        demo.client.activate("sequencer", {"steps": [{"name": "a", "skills": [{"skill": "ticker"}],
                                                      "on_success": "nowhere"}]})
    with pytest.raises(ActivationRefused, match=r"no skill 'tiker'.*Did you mean 'ticker'"):
        demo.client.activate("sequencer", {"steps": [{"name": "a", "skills": [{"skill": "tiker"}],
                                                      "on_success": "succeed"}]})


def test_deliberative_sequencer_runs_one_deliberative_skill_at_a_time(demo):
    ok = [{"name": "t", "skills": [{"skill": "tally", "params": {"target": 2}}], "on_success": "succeed"}]
    assert demo.client.activate("deliberative_sequencer", {"steps": ok}).wait(timeout=10).state is SkillState.SUCCEEDED
    with pytest.raises(ActivationRefused, match="exactly one deliberative skill per step"):
        demo.client.activate("deliberative_sequencer", {"steps": [
            {"name": "t", "skills": [{"skill": "ticker"}], "on_success": "succeed"}]})
