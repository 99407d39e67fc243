"""Reward terms vs hand-computed values (learned/rewards.py)."""

import math

import numpy as np
from pedibench.learned import rewards as R


def test_terms_match_hand_computed_values():
    qd = np.array([[1.0, 2.0] + [0.0] * 10])
    qd_prev = np.array([[0.0, 1.0] + [0.0] * 10])
    tau = np.array([[3.0, -4.0] + [0.0] * 10])
    a = np.array([[0.5] + [0.0] * 11])
    a_prev = np.array([[-0.5] + [0.0] * 11])
    t = R.reward_terms(np.array([0.4]), qd, qd_prev, tau, a, a_prev, np.array([2]), np.array([False]), dt_s=0.02)
    assert math.isclose(t["foot_tracking"][0], math.exp(-0.5), rel_tol=1e-12)
    assert math.isclose(t["foot_tracking_sharp"][0], math.exp(-((0.4 / 0.15) ** 2)), rel_tol=1e-12)
    assert t["joint_vel"][0] == 5.0
    assert math.isclose(t["joint_acc"][0], (1 / 0.02) ** 2 * 2, rel_tol=1e-12)
    assert t["torque"][0] == 25.0
    assert t["action_rate"][0] == 1.0
    assert t["collisions"][0] == 2.0
    assert t["termination"][0] == 0.0


def test_total_is_weighted_sum_times_dt():
    terms = {k: np.array([1.0, 2.0]) for k in R.REWARD_WEIGHTS}
    tot = R.total_reward(terms, R.REWARD_WEIGHTS, 0.02)
    expected = 0.02 * sum(R.REWARD_WEIGHTS.values())
    np.testing.assert_allclose(tot, [expected, 2 * expected], rtol=1e-12)


def test_paper_weights():
    w = R.REWARD_WEIGHTS
    assert (w["foot_tracking"], w["joint_vel"], w["joint_acc"], w["torque"]) == (15.0, -5e-2, -5e-6, -2e-5)
    assert (w["action_rate"], w["collisions"], w["termination"]) == (-1e-2, -2.0, -80.0)


def test_tracking_kernels_decrease_with_error():
    e = np.linspace(0, 1, 11)
    assert np.all(np.diff(R.foot_tracking(e)) < 0)
    assert np.all(np.diff(R.foot_tracking_sharp(e)) < 0)
    assert R.foot_tracking(np.array([0.0]))[0] == 1.0


def test_base_approach_pays_speed_toward_a_target_out_of_reach_and_its_maximum_within_reach():
    from pedibench.learned.rewards import base_approach

    to_target = np.array([[2.0, 0.0], [2.0, 0.0], [0.0, -1.5], [0.3, 0.2], [2.0, 0.0]])
    vel = np.array([[0.25, 0.0], [-0.25, 0.0], [0.0, -2.0], [0.0, 0.0], [0.0, 0.25]])
    r = base_approach(vel, to_target, radius_m=0.7, v_ref_m_s=0.5)
    # toward: 0.25/0.5; away: -0.5; fast toward: clipped to 1; within 0.7 m: 1 whatever the speed; sideways: 0
    np.testing.assert_allclose(r, [0.5, -0.5, 1.0, 1.0, 0.0], atol=1e-12)


def test_base_approach_is_a_term_only_when_its_inputs_are_given():
    n = 3
    args = (np.ones(n), np.zeros((n, 12)), np.zeros((n, 12)), np.zeros((n, 12)), np.zeros((n, 12)),
            np.zeros((n, 12)), np.zeros(n), np.zeros(n, bool), 0.02)  # fmt: skip
    assert "base_approach" not in R.reward_terms(*args)
    t = R.reward_terms(*args, base_vel_xy_world=np.zeros((n, 2)), base_to_target_xy_m=np.ones((n, 2)))
    np.testing.assert_allclose(t["base_approach"], 0.0, atol=1e-12)


def test_hip_approach_uses_the_hip_radius_and_is_a_term_only_when_its_inputs_are_given():
    n = 3
    args = (np.ones(n), np.zeros((n, 12)), np.zeros((n, 12)), np.zeros((n, 12)), np.zeros((n, 12)),
            np.zeros((n, 12)), np.zeros(n), np.zeros(n, bool), 0.02)  # fmt: skip
    assert "hip_approach" not in R.reward_terms(*args)
    # 0.69 m away: within the hip's 0.7 m disc (maximum); 0.71 m: pays only speed toward it (here 0.3 m/s)
    to_target = np.array([[0.69, 0.0], [0.71, 0.0], [0.0, 0.71]])
    vel = np.array([[0.0, 0.0], [0.3, 0.0], [0.0, -0.3]])
    t = R.reward_terms(*args, hip_vel_xy_world=vel, hip_to_target_xy_m=to_target)
    np.testing.assert_allclose(t["hip_approach"], [1.0, 0.6, -0.6], atol=1e-12)
    assert "base_approach" not in t


def test_the_command_line_adds_the_optional_terms_and_overrides_the_termination_weight():
    from pedibench.learned.train import build_parser, reward_weights

    assert reward_weights(build_parser().parse_args([])) == R.REWARD_WEIGHTS
    w = reward_weights(build_parser().parse_args(["--hip-approach-weight", "5", "--termination-weight", "-1000"]))
    assert reward_weights(build_parser().parse_args(["--heading-weight", "3"]))["target_heading"] == 3.0
    assert reward_weights(build_parser().parse_args(["--lateral-speed-weight", "-20"]))["lateral_speed"] == -20.0
    assert build_parser().parse_args(["--current-box-share", "0.5"]).current_box_share == 0.5
    assert w["hip_approach"] == 5.0 and w["termination"] == -1000.0 and "base_approach" not in w
    assert {k: v for k, v in w.items() if k not in ("hip_approach", "termination")} == {
        k: v for k, v in R.REWARD_WEIGHTS.items() if k != "termination"
    }


def test_the_approach_speed_sets_the_hip_speed_that_earns_the_full_term():
    n = 2
    args = (np.ones(n), np.zeros((n, 12)), np.zeros((n, 12)), np.zeros((n, 12)), np.zeros((n, 12)),
            np.zeros((n, 12)), np.zeros(n), np.zeros(n, bool), 0.02)  # fmt: skip
    vel, to_target = np.array([[0.1, 0.0], [0.3, 0.0]]), np.array([[1.0, 0.0], [1.0, 0.0]])
    t = R.reward_terms(*args, hip_vel_xy_world=vel, hip_to_target_xy_m=to_target, approach_speed_m_s=0.25)
    np.testing.assert_allclose(t["hip_approach"], [0.4, 1.0], atol=1e-12)
    t = R.reward_terms(*args, hip_vel_xy_world=vel, hip_to_target_xy_m=to_target)  # the default, 0.5 m/s
    np.testing.assert_allclose(t["hip_approach"], [0.2, 0.6], atol=1e-12)
    # the base-centred term takes the same speed (1.5 m: outside its 1.0 m radius)
    t = R.reward_terms(*args, base_vel_xy_world=vel, base_to_target_xy_m=1.5 * to_target, approach_speed_m_s=0.25)
    np.testing.assert_allclose(t["base_approach"], [0.4, 1.0], atol=1e-12)


def test_the_heading_term_is_the_cosine_to_a_target_out_of_hip_reach_and_its_maximum_within():
    heading = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 2.0], [1.0, 0.0]])  # any length: only the direction counts
    to_target = np.array([[1.0, 1.0], [-2.0, 0.0], [1.0, 1.0], [-0.5, 0.0]])
    hip_to_target = np.array([[0.8, 0.8], [-2.3, 0.1], [0.8, 0.8], [-0.6, 0.1]])  # the last within 0.7 m
    np.testing.assert_allclose(R.target_heading(heading, to_target, hip_to_target), [0.5**0.5, -1.0, 0.5**0.5, 1.0],
                               atol=1e-12)  # fmt: skip
    n = 4
    args = (np.ones(n), np.zeros((n, 12)), np.zeros((n, 12)), np.zeros((n, 12)), np.zeros((n, 12)),
            np.zeros((n, 12)), np.zeros(n), np.zeros(n, bool), 0.02)  # fmt: skip
    t = R.reward_terms(*args, base_to_target_xy_m=to_target, hip_to_target_xy_m=hip_to_target)
    assert "target_heading" not in t and "base_approach" not in t and "hip_approach" not in t
    t = R.reward_terms(*args, base_to_target_xy_m=to_target, hip_to_target_xy_m=hip_to_target,
                       base_heading_xy_world=heading)  # fmt: skip
    assert set(t) - set(R.REWARD_WEIGHTS) == {"target_heading"}


def test_the_lateral_term_is_the_squared_sideways_speed_out_of_hip_reach_and_zero_within():
    vy = np.array([0.3, -0.5, 0.4, 0.0])
    hip_to_target = np.array([[0.0, 1.0], [0.5, 0.6], [0.3, 0.3], [2.0, 0.0]])  # the third within 0.7 m
    np.testing.assert_allclose(R.lateral_speed_sq(vy, hip_to_target), [0.09, 0.25, 0.0, 0.0], atol=1e-12)
    n = 4
    args = (np.ones(n), np.zeros((n, 12)), np.zeros((n, 12)), np.zeros((n, 12)), np.zeros((n, 12)),
            np.zeros((n, 12)), np.zeros(n), np.zeros(n, bool), 0.02)  # fmt: skip
    assert "lateral_speed" not in R.reward_terms(*args, hip_to_target_xy_m=hip_to_target)
    t = R.reward_terms(*args, hip_to_target_xy_m=hip_to_target, base_vel_y_base_m_s=vy)
    assert set(t) - set(R.REWARD_WEIGHTS) == {"lateral_speed"}
    # a penalty: with a negative weight, a side-step out of reach lowers the reward by w * v_y^2 * dt
    w = R.REWARD_WEIGHTS | {"lateral_speed": -20.0}
    base = R.total_reward({k: v for k, v in t.items() if k != "lateral_speed"}, R.REWARD_WEIGHTS, 0.02)
    np.testing.assert_allclose(R.total_reward(t, w, 0.02) - base, -20.0 * 0.02 * np.array([0.09, 0.25, 0, 0]),
                               atol=1e-12)  # fmt: skip
