import pytest

from ad_arch import Level, Params, Skill, SkillKind, check_skill, from_skill
from ad_arch.checker import skill_problems
from ad_arch.errors import SkillContractError
from ad_arch.registry import registered
from schemas.demo import Count


@pytest.mark.parametrize("name", sorted(registered()))
def test_every_registered_skill_passes_the_checker(name):
    check_skill(registered()[name])


def test_checker_lists_every_problem():
    class Broken(Skill):
        name = "bad/name"
        level = Level.DELIBERATIVE
        kind = SkillKind.PERCEPTIVE
        inputs = {"count": from_skill("ticker", "count", Count)}
        trigger = "missing"
        rate_hz = 10.0
        events = {"child_lost": None}

        def step(self):
            return None

    problems = " | ".join(skill_problems(Broken))
    for expected in ("valid name", "deliberative skills", "exactly one of", "not one of the inputs",
                     "reserved", "must accept the inputs ['count']"):
        assert expected in problems
    with pytest.raises(SkillContractError):
        check_skill(Broken)


def test_the_framework_s_own_names_are_reserved():
    class Clashing(Skill):
        name = "clashing"
        outputs = {"heartbeat": Count}
        events = {"required_child_lost": None}
        rate_hz = 10.0

        def step(self):
            return None

    problems = " | ".join(skill_problems(Clashing))
    assert "data object name 'heartbeat' is reserved" in problems
    assert "event name 'required_child_lost' is reserved" in problems


def test_always_active_needs_default_params():
    class Needs(Params):
        gain: float

    class Always(Skill):
        name = "always"
        always_active = True
        params = Needs
        rate_hz = 1.0

        def step(self):
            return None

    assert any("default parameters" in p for p in skill_problems(Always))
