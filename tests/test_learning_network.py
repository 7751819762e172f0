"""The learning network of Boada et al. (2002), on its own and on the kinematic stand-in."""

from __future__ import annotations

import functools
import math

import msgpack
import numpy as np
import pytest
from pydantic import ValidationError

from ad_arch.learning import (
    Activated,
    NetworkParams,
    NetworkState,
    StochasticRBFNetwork,
    orientation_network_params,
    reward,
    watch_network_params,
)
from ad_arch.learning import kinematics as km

SEEDS = range(20)


def small_params(**overrides: object) -> NetworkParams:
    fields: dict[str, object] = {
        "n_inputs": 2,
        "n_outputs": 2,
        "beta": 1.0,
        "nu": 0.3,
        "sigma_rbf": 0.2,
        "a_min": 0.2,
        "sigma_action_initial": 0.5,
        "sigma_action_min": 0.05,
        "reward_k": 4.0,
        "seed": 0,
    }
    fields.update(overrides)
    return NetworkParams.model_validate(fields)


def receptive_radius(params: NetworkParams) -> float:
    """Distance at which a node's activation (eq. 1) equals a_min."""
    return params.sigma_rbf * math.sqrt(math.log(1.0 / params.a_min))


WATCH_REWARD_K = watch_network_params(0).reward_k
WATCH_LIMITS = np.full(2, km.PanTiltCameraConfig().max_rate_rad_s)  # the stand-in's motor limits, as the skill's
ORIENTATION_LIMITS = np.array([km.OrientationConfig().max_body_rate_rad_s])
ORIENTATION_REWARD_K = orientation_network_params(0).reward_k


def watch_run(
    start_px: tuple[float, float] = km.WATCH_START_PIXEL,
) -> functools.partial[km.CycleResult]:
    return functools.partial(km.run_watch_cycle, reward_k=WATCH_REWARD_K, start_px=start_px)


# --- input layer -------------------------------------------------------------------------


def test_first_input_allocates_a_node_centred_on_it() -> None:
    network = StochasticRBFNetwork(small_params())
    x = np.array([0.3, -0.4])
    network.act(x)
    assert network.size == 1
    np.testing.assert_array_equal(network.centres[0], x)


def test_node_is_allocated_only_when_every_activation_is_below_a_min() -> None:
    params = small_params()
    radius = receptive_radius(params)
    network = StochasticRBFNetwork(params)
    network.act(np.array([0.0, 0.0]))

    network.act(np.array([0.99 * radius, 0.0]))
    assert network.size == 1

    outside = np.array([1.01 * radius, 0.0])
    network.act(outside)
    assert network.size == 2
    np.testing.assert_array_equal(network.centres[1], outside)

    # Between the two nodes, both activations are above a_min: no new node.
    network.act(np.array([0.5 * radius, 0.0]))
    assert network.size == 2

    # Equidistant from both but beyond the receptive radius of each.
    beside = np.array([0.5 * radius, 0.95 * radius])
    raw, _ = network.activations(beside)
    assert np.all(raw < params.a_min)
    network.act(beside)
    assert network.size == 3
    np.testing.assert_array_equal(network.centres[2], beside)


def test_inputs_outside_the_unit_box_are_not_clipped() -> None:
    network = StochasticRBFNetwork(small_params())
    far = np.array([5.0, -7.0])
    network.act(far)
    np.testing.assert_array_equal(network.centres[0], far)


def test_activations_follow_eq_1_and_normalise_to_one() -> None:
    params = small_params()
    network = StochasticRBFNetwork(params)
    generator = np.random.default_rng(7)
    for x in generator.uniform(-1.0, 1.0, size=(40, 2)):
        network.act(x)
    assert network.size > 5
    for x in generator.uniform(-1.0, 1.0, size=(20, 2)):
        raw, normalised = network.activations(x)
        expected = np.exp(-np.sum((network.centres - x) ** 2, axis=1) / params.sigma_rbf**2)
        np.testing.assert_allclose(raw, expected)
        assert normalised.sum() == pytest.approx(1.0)


# --- output layer ------------------------------------------------------------------------


def test_recommended_action_is_the_weighted_sum_and_explore_false_takes_it() -> None:
    network = StochasticRBFNetwork(small_params(initial_weight_scale=0.5))
    for centre in ([0.0, 0.0], [0.3, 0.0], [0.0, 0.3]):
        network.act(np.array(centre))
    x = np.array([0.1, 0.1])
    _, normalised = network.activations(x)
    weights = np.array(network.to_state().weights)
    action = network.act(x, explore=False)
    np.testing.assert_allclose(action.recommended, normalised @ weights)
    np.testing.assert_array_equal(action.final, action.recommended)


def test_exploration_is_normal_around_the_recommendation_with_the_initial_sigma() -> None:
    params = small_params()
    network = StochasticRBFNetwork(params)
    x = np.array([0.2, 0.2])
    actions = [network.act(x) for _ in range(4000)]
    assert network.size == 1
    noise = np.array([a.final - a.recommended for a in actions])
    assert np.all(np.array([a.sigma for a in actions]) == params.sigma_action_initial)
    np.testing.assert_allclose(noise.mean(axis=0), 0.0, atol=0.03)
    np.testing.assert_allclose(noise.std(axis=0), params.sigma_action_initial, rtol=0.05)


def test_sigma_decreases_as_a_situation_is_practised_and_not_elsewhere() -> None:
    params = small_params()
    network = StochasticRBFNetwork(params)
    practised = np.array([0.0, 0.0])
    for _ in range(100):
        network.act(practised)
        network.reinforce(0.5)
    assert network.act(practised).sigma < 0.1
    assert network.act(np.array([0.9, 0.9])).sigma == params.sigma_action_initial


@pytest.mark.parametrize("n_outputs", [1, 2])
@pytest.mark.parametrize(("better", "direction"), [(0.8, 1.0), (0.2, -1.0)])
def test_update_follows_exploration_that_helped_and_reverses_one_that_hurt(
    n_outputs: int, better: float, direction: float
) -> None:
    """The reading of eq. 6 keeps the direction, also with a single output,
    where the printed normalisation always gives a ratio of 1."""
    network = StochasticRBFNetwork(small_params(n_outputs=n_outputs))
    x = np.array([0.0, 0.0])
    network.act(x)
    network.reinforce(0.5)  # the node's first reward: nothing to compare with
    before = network.act(x, explore=False).recommended.copy()
    network.end_cycle()
    explored = network.act(x)
    network.reinforce(better)
    after = network.act(x, explore=False).recommended
    step = after - before
    noise = explored.final - explored.recommended
    assert np.all(np.sign(step) == direction * np.sign(noise))
    # With a fresh trace, dw = beta * dr * (1 - nu) * noise / sigma (eq. 6-8, in = 1).
    expected = 1.0 * (better - 0.5) * 0.7 * noise / explored.sigma
    np.testing.assert_allclose(step, expected)


def test_first_reinforcement_of_a_node_changes_no_weight() -> None:
    network = StochasticRBFNetwork(small_params())
    network.act(np.array([0.0, 0.0]))
    weights_before = network.to_state().weights
    network.reinforce(0.9)
    assert network.to_state().weights == weights_before


def test_only_activated_nodes_update_their_reward_and_weights() -> None:
    network = StochasticRBFNetwork(small_params())
    near, far = np.array([0.0, 0.0]), np.array([0.8, 0.8])
    for x in (near, far):
        network.act(x)
        network.reinforce(0.5)
    before = network.to_state()
    for reinforcement in (0.9, 0.1, 0.7):
        network.act(near)
        network.reinforce(reinforcement)
    after = network.to_state()
    assert after.weights[1] == before.weights[1]
    assert after.node_rewards[1] == before.node_rewards[1] == 0.5
    assert after.node_rewards[0] == 0.7
    assert after.weights[0] != before.weights[0]


def test_with_the_nearest_reading_only_the_nearest_node_of_the_receptive_field_learns() -> None:
    """Two nodes both above a_min for an input between them: with ``activated=nearest`` only
    the nearer one takes the reinforcement and changes its weights (eq. 9)."""
    params = small_params(activated=Activated.NEAREST)
    network = StochasticRBFNetwork(params)
    radius = receptive_radius(params)
    first, second = np.array([0.0, 0.0]), np.array([1.1 * radius, 0.0])
    for x in (first, second):
        network.act(x)
        network.reinforce(0.5)
    between = np.array([0.4 * radius, 0.0])  # nearer the first node, within both receptive fields
    raw, _ = network.activations(between)
    assert np.all(raw >= params.a_min)
    before = network.to_state()
    for reinforcement in (0.9, 0.1, 0.7):
        network.act(between)
        network.reinforce(reinforcement)
    after = network.to_state()
    assert after.node_rewards == [0.7, 0.5]
    assert after.weights[1] == before.weights[1]
    assert after.weights[0] != before.weights[0]
    assert after.node_experience[1] == before.node_experience[1]


def test_exploration_beyond_the_actuator_limit_is_not_credited() -> None:
    """A recommendation past the limit with the final action past it too performs the limit
    both ways: eq. 7's eligibility is zero and no weight moves, whatever the reward change."""
    network = StochasticRBFNetwork(small_params(n_outputs=1, sigma_action_initial=0.01, sigma_action_min=0.01,
                                                initial_weight_scale=0.0))
    x = np.array([0.0, 0.0])
    network.act(x)
    network.reinforce(0.5)
    network.end_cycle()
    state = network.to_state()
    network = StochasticRBFNetwork.from_state(state.model_copy(update={"weights": [[2.0]]}))
    limits = np.array([1.5])
    action = network.act(x, limits=limits)
    assert abs(float(action.final[0]) - 2.0) < 0.1
    np.testing.assert_array_equal(action.performed, limits)
    network.reinforce(0.9)
    assert network.to_state().weights == [[2.0]]
    # without limits the same exploration is credited
    free = StochasticRBFNetwork.from_state(state.model_copy(update={"weights": [[2.0]]}))
    free.act(x)
    free.reinforce(0.9)
    assert free.to_state().weights != [[2.0]]


def test_limits_must_match_the_outputs() -> None:
    network = StochasticRBFNetwork(small_params())
    with pytest.raises(ValueError, match="limits must have shape"):
        network.act(np.array([0.0, 0.0]), limits=np.array([1.0]))


# --- reward and validation ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("error", "k", "expected"),
    [
        (0.0, 4.0, 1.0),
        (1.0, 2.0, math.exp(-1.0)),
        (-1.0, 2.0, math.exp(-1.0)),
        (0.5, 4.0, math.exp(-0.5)),
        (40.0, 1.0 / 1600.0, math.exp(-0.5)),
    ],
)
def test_reward_is_eq_10(error: float, k: float, expected: float) -> None:
    assert reward(error, k) == pytest.approx(expected)


@pytest.mark.parametrize("error", [math.nan, math.inf, -math.inf])
def test_reward_rejects_a_non_finite_error(error: float) -> None:
    with pytest.raises(ValueError, match="error must be finite"):
        reward(error, 1.0)


@pytest.mark.parametrize("k", [0.0, -1.0, math.nan])
def test_reward_rejects_a_bad_k(k: float) -> None:
    with pytest.raises(ValueError, match="k must be finite and positive"):
        reward(0.1, k)


@pytest.mark.parametrize("x", [[0.1], [0.1, 0.2, 0.3], [[0.1, 0.2]]])
def test_act_rejects_a_wrong_input_dimension(x: list[float]) -> None:
    network = StochasticRBFNetwork(small_params())
    with pytest.raises(ValueError, match=r"input must have shape \(2,\)"):
        network.act(np.array(x))


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_act_rejects_a_non_finite_input(bad: float) -> None:
    network = StochasticRBFNetwork(small_params())
    with pytest.raises(ValueError, match="input must be finite"):
        network.act(np.array([0.1, bad]))
    assert network.size == 0


@pytest.mark.parametrize("reinforcement", [-0.1, 1.5, math.nan])
def test_reinforce_rejects_a_reinforcement_outside_0_1(reinforcement: float) -> None:
    network = StochasticRBFNetwork(small_params())
    network.act(np.array([0.0, 0.0]))
    with pytest.raises(ValueError, match=r"reinforcement must be finite and in \[0, 1\]"):
        network.reinforce(reinforcement)


def test_reinforce_needs_an_act_each_time() -> None:
    network = StochasticRBFNetwork(small_params())
    with pytest.raises(RuntimeError, match="preceding act"):
        network.reinforce(0.5)
    network.act(np.array([0.0, 0.0]))
    network.reinforce(0.5)
    with pytest.raises(RuntimeError, match="preceding act"):
        network.reinforce(0.5)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("beta", 0.0),
        ("beta", math.inf),
        ("nu", 1.0),
        ("sigma_rbf", -0.2),
        ("a_min", 1.0),
        ("sigma_action_min", 0.9),
        ("n_inputs", 0),
        ("reward_k", math.nan),
        ("learning_rate", 0.1),
    ],
)
def test_params_reject_bad_values_and_unknown_fields(field: str, value: float) -> None:
    with pytest.raises(ValidationError, match=field if field != "sigma_action_min" else "exceed"):
        small_params(**{field: value})


# --- learning on the kinematic stand-in --------------------------------------------------


def test_stand_in_camera_starts_at_the_paper_position_and_couples_pan_and_tilt() -> None:
    camera = km.PanTiltCamera(km.PanTiltCameraConfig(), km.WATCH_START_PIXEL)
    start = camera.target_px()
    assert start is not None
    np.testing.assert_allclose(start, km.WATCH_START_PIXEL)
    moved = camera.step(-1.0, 0.0).target_px
    assert moved is not None
    assert moved[0] < start[0] and abs(moved[1] - start[1]) > 5.0


def test_stand_in_saturates_the_rates_and_says_so() -> None:
    camera = km.PanTiltCamera(km.PanTiltCameraConfig(), (0.0, 0.0))
    assert camera.step(-9.0, 0.2).applied_rates_rad_s == (-1.5, 0.2)


def test_watch_is_learned_within_six_cycles_and_reward_improves() -> None:
    learned_cycles = []
    improved = 0
    for seed in SEEDS:
        network = StochasticRBFNetwork(watch_network_params(seed))
        results = km.learn_cycles(network, watch_run(), 12, limits=WATCH_LIMITS)
        learned_cycles.append(km.first_learned_cycle(results))
        first, last_three = results[0].mean_reward, [r.mean_reward for r in results[-3:]]
        improved += float(np.mean(last_three)) > first
    within_six = sum(1 for c in learned_cycles if c is not None and c <= 6)
    assert within_six >= 17, learned_cycles
    assert improved >= 17


def test_learned_watch_centres_from_new_starts_without_forgetting_the_first() -> None:
    new_starts = [(-100.0, 60.0), (80.0, -70.0), (-130.0, -90.0)]
    kept_original = centres_new = 0
    for seed in SEEDS:
        network = StochasticRBFNetwork(watch_network_params(seed))
        km.learn_cycles(network, watch_run(), 8, limits=WATCH_LIMITS)
        for start in new_starts:
            km.learn_cycles(network, watch_run(start_px=start), 4, limits=WATCH_LIMITS)
        greedy = km.network_policy(network, explore=False, limits=WATCH_LIMITS)
        kept_original += watch_run()(greedy, None).done
        centres_new += all(watch_run(start_px=start)(greedy, None).done for start in new_starts)
    assert kept_original >= 16
    assert centres_new >= 15


def test_orientation_is_learned_within_four_cycles_and_gets_faster() -> None:
    learned_cycles = []
    first_steps, greedy_steps = [], []
    run = functools.partial(km.run_orientation_cycle, reward_k=ORIENTATION_REWARD_K)
    for seed in SEEDS:
        network = StochasticRBFNetwork(orientation_network_params(seed))
        results = km.learn_cycles(network, run, 8, limits=ORIENTATION_LIMITS)
        learned_cycles.append(km.first_learned_cycle(results))
        first_steps.append(results[0].steps)
        greedy = run(km.network_policy(network, explore=False, limits=ORIENTATION_LIMITS), None)
        greedy_steps.append(greedy.steps if greedy.done else math.inf)
    within_four = sum(1 for c in learned_cycles if c is not None and c <= 4)
    assert within_four >= 17, learned_cycles
    assert np.median(greedy_steps) < 0.5 * np.median(first_steps)


# --- persistence -------------------------------------------------------------------------


def test_state_round_trip_through_msgpack_gives_identical_actions() -> None:
    network = StochasticRBFNetwork(watch_network_params(3))
    km.learn_cycles(network, watch_run(), 5)
    packed = msgpack.packb(network.to_state().model_dump(mode="json"))
    restored = StochasticRBFNetwork.from_state(
        NetworkState.model_validate(msgpack.unpackb(packed))
    )
    assert restored.size == network.size
    assert restored.reward_history == network.reward_history
    generator = np.random.default_rng(11)
    for x in generator.uniform(-1.2, 1.2, size=(30, 2)):  # some allocate new nodes
        np.testing.assert_array_equal(
            restored.act(x, explore=False).final, network.act(x, explore=False).final
        )
    # The generator is restored too, so learning continues identically.
    original_results = km.learn_cycles(network, watch_run(), 2)
    restored_results = km.learn_cycles(restored, watch_run(), 2)
    assert [r.errors for r in restored_results] == [r.errors for r in original_results]


def test_state_with_mismatched_rows_is_rejected() -> None:
    network = StochasticRBFNetwork(small_params())
    network.act(np.array([0.0, 0.0]))
    fields = network.to_state().model_dump()
    fields["weights"] = []
    with pytest.raises(ValidationError, match="weights has 0 rows"):
        NetworkState.model_validate(fields)


# --- delayed reinforcement and the state as a message --------------------------------------


def test_with_a_reward_delay_the_action_before_last_is_reinforced() -> None:
    network = StochasticRBFNetwork(small_params(n_outputs=1, reward_delay=1))
    x = np.array([0.0, 0.0])
    network.act(x)
    network.act(x)
    network.reinforce(0.5)  # the first action's, and the node's first reward: no update
    assert network.pending == 1
    network.end_cycle()
    assert network.pending == 0
    before = network.act(x, explore=False).recommended.copy()
    network.end_cycle()
    reinforced = network.act(x)
    network.act(x)
    network.reinforce(0.8)
    after = network.act(x, explore=False).recommended
    noise = reinforced.final - reinforced.recommended
    np.testing.assert_allclose(after - before, 1.0 * (0.8 - 0.5) * 0.7 * noise / reinforced.sigma)


def test_waiting_actions_are_bounded_and_a_node_allocated_meanwhile_is_inactive_for_them() -> None:
    params = small_params(reward_delay=1)
    network = StochasticRBFNetwork(params)
    near, far = np.array([0.0, 0.0]), np.array([0.9, 0.9])
    for _ in range(3):
        network.act(near)
    assert network.pending == 2  # reward_delay + 1; the oldest was forgotten
    network.act(far)  # allocates a second node while an action of the first waits
    assert network.size == 2
    network.reinforce(0.4)
    state = network.to_state()
    assert state.node_rewards == [0.4, None] and state.node_experience[1] == 0.0


def test_the_network_state_is_a_message_for_long_term_memory() -> None:
    from schemas import decode_as, encode, schema_class
    from schemas.memory import MemoryWrite

    network = StochasticRBFNetwork(watch_network_params(1))
    km.learn_cycles(network, watch_run(), 2)
    state = network.to_state()
    assert schema_class("ad.NetworkState") is NetworkState
    assert decode_as(encode(state), NetworkState) == state
    write = decode_as(encode(MemoryWrite(writer="watch", value=state)), MemoryWrite)
    assert write.value == state and write.value_schema == "ad.NetworkState"
