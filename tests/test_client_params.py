"""Activation parameters: a mapping for a skill whose class this process has is validated before it is sent."""

import pytest

from ad_arch.client import activation_values
from ad_arch.errors import ActivationRefused, InvalidParameters
from schemas.demo import Count
from skills.ticker import TickerParams  # importing the module registers the ticker in this process


def test_a_mapping_for_a_loaded_skill_is_validated_and_the_error_names_the_skill_and_the_field():
    with pytest.raises(InvalidParameters, match=r"ticker.*increment") as refused:
        activation_values("ticker", {"increment": 0})
    assert isinstance(refused.value, ActivationRefused) and refused.value.skill == "ticker"
    with pytest.raises(InvalidParameters, match="no_such_field"):
        activation_values("ticker", {"no_such_field": 1})


def test_valid_parameters_are_sent_as_given():
    assert activation_values("ticker", {"increment": 2}) == {"increment": 2}
    assert activation_values("ticker", TickerParams(increment=3))["increment"] == 3
    assert activation_values("ticker", None) == {}


def test_a_mapping_for_a_skill_not_loaded_here_is_left_to_the_skill():
    assert activation_values("not_loaded_here", {"anything": [1, 2]}) == {"anything": [1, 2]}


def test_another_model_than_the_skill_s_is_validated_as_its_values():
    with pytest.raises(InvalidParameters, match="ticker"):
        activation_values("ticker", Count(value=1, stamp=0.0))


def test_client_activate_refuses_bad_parameters_before_sending_them(system):
    # No ticker runs: had the request been sent, the client would raise SkillNotFound.
    with pytest.raises(InvalidParameters, match="increment"):
        system.client.activate("ticker", {"increment": -1}, timeout=0.5)
