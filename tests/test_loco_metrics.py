"""Loco-pedipulation metrics on hand-made traces with known answers (explicit tolerances)."""

import numpy as np
import pytest

from pedibench.harness import loco_metrics as lm
from pedibench.harness.scenes import carried_without_touch, walk_through_success
from pedibench.report.summary import loco_figures, loco_success

DT = 0.02
T = np.round(np.arange(0, 10 + 1e-9, DT), 6)


def _moving_target(v=0.3, t0=1.0, t1=7.0):
    """A target that holds at x = 0 until t0, moves along +x at v until t1, then holds: (K, 3) m."""
    x = v * (np.clip(T, t0, t1) - t0)
    return np.c_[x, np.zeros_like(x), np.zeros_like(x)]


def test_error_while_moving_mean_and_rms():
    e = np.where(T < 5.0, 0.1, 0.3)  # 0.1 m for the first half of [1, 9], 0.3 m for the second
    mean, rms = lm.error_while_moving(e, T, 1.0, 9.0)
    w = (T >= 1.0) & (T <= 9.0)
    assert mean == pytest.approx(e[w].mean(), abs=1e-12)
    assert 0.19 < mean < 0.21 and rms == pytest.approx(np.sqrt(np.mean(e[w] ** 2)), abs=1e-12)
    assert rms > mean  # RMS weighs the larger errors more
    assert np.isnan(lm.error_while_moving(e, T, 20.0, 30.0)[0])  # no sample in the window


def test_lag_of_a_foot_that_follows_half_a_second_late():
    target = _moving_target()
    foot = np.c_[0.3 * (np.clip(T - 0.5, 1.0, 7.0) - 1.0), np.zeros(len(T)), np.full(len(T), 0.02)]  # 2 cm above
    lag, err_at_lag = lm.lag_s(T, foot, target, 1.0, 7.0)
    assert lag == pytest.approx(0.5, abs=DT / 2)
    assert err_at_lag == pytest.approx(0.02, abs=1e-3)  # only the 2 cm offset is left once the delay is removed
    mean, _ = lm.error_while_moving(np.linalg.norm(foot - target, axis=1), T, 1.0, 7.0)
    assert mean > 0.1  # unshifted, the delay costs ~0.15 m


def test_lag_of_a_foot_that_never_moves_is_the_longest_shift():
    target = _moving_target()
    foot = np.zeros((len(T), 3))
    lag, _ = lm.lag_s(T, foot, target, 1.0, 7.0, max_lag_s=3.0)
    assert lag == pytest.approx(3.0, abs=1e-9)
    lag, _ = lm.lag_s(T, foot, target, 1.0, 2.0, max_lag_s=3.0)  # capped by the window's length
    assert lag == pytest.approx(1.0, abs=1e-9)


def test_contact_times_and_the_first_lift():
    c = np.ones(len(T), bool)
    c[0] = False  # dropped 2 mm at reset: not a lift
    c[(T >= 1.0) & (T < 3.0)] = False  # lifted at 1 s
    c[(T >= 3.0) & (T < 3.5)] = True  # touches for 0.5 s
    c[T >= 3.5] = False
    assert lm.first_lift_s(T, c) == pytest.approx(1.0)
    assert lm.contact_time_s(T, c, 1.0) == pytest.approx(0.5, abs=1e-9)
    assert lm.contact_time_s(T, c, 0.0, 1.0) == pytest.approx(1.0 - DT, abs=1e-9)  # first sample out of contact
    lift, touched = lm.contact_after_lift_s(T, c)
    assert lift == pytest.approx(1.0) and touched == pytest.approx(0.5, abs=1e-9)
    assert lm.contact_after_lift_s(T, np.ones(len(T), bool)) == (None, None)  # never lifts
    assert lm.first_lift_s(T, np.zeros(len(T), bool)) == 0.0  # never in contact: up from the start


TRACE = {
    "frame": "control",
    "t_s": [0.0, 1.0, 2.0, 3.0, 4.0],
    "base_xy_m": [[0, 0], [0, 0], [0.3, 0.4], [0.3, 0.4], [0.3, 1.4]],
    "touchdown": [
        [[1.2, 0.4, 0.2], [1.2, 0.4, 0.2]],  # leg 0: lands 0.2 m ahead, then again in the same place (not a step)
        [],  # leg 1 is the swing leg: never counted
        [[0.5, -0.3, -0.2], [2.5, -0.1, -0.2]],  # leg 2: re-touch at its start (before 1 s), then a step
        [[2.0, -0.3, 0.21]],  # leg 3: 1 cm from its start: not a step
    ],
    "liftoff_t_s": [[1.0], [0.5], [2.3], [1.9]],
    "feet_xy_start_m": [[0.4, 0.0], [0.4, -0.2], [-0.3, -0.2], [-0.3, 0.2]],
    "swing_leg": 1,
}


def test_distance_walked_and_steps():
    assert lm.distance_walked_m(TRACE) == pytest.approx(0.5 + 1.0, abs=1e-12)
    assert lm.distance_walked_m(TRACE, after_s=2.5) == pytest.approx(1.0, abs=1e-12)
    assert lm.steps(TRACE) == 2  # leg 0's first touchdown and leg 2's second
    assert lm.steps(TRACE, after_s=2.0) == 1


def test_episode_metrics_of_a_three_legged_follower():
    target = _moving_target()
    foot = target + [0.0, 0.0, 0.05]
    contact = np.ones(len(T), bool)
    contact[T >= 0.5] = False  # lifted at 0.5 s and kept up
    m = lm.episode_loco_metrics(T, foot, target, contact, TRACE, 1.0, 7.0)
    assert m["moving_error_mean_m"] == pytest.approx(0.05, abs=1e-9)
    assert m["moving_error_rms_m"] == pytest.approx(0.05, abs=1e-9)
    assert m["lag_s"] == pytest.approx(0.0, abs=1e-9)
    assert m["swing_ground_contact_s"] == 0.0 and m["swing_contact_after_lift_s"] == 0.0
    assert m["swing_lift_s"] == pytest.approx(0.5)
    # walking: the stance legs' air spells from 1 s on (gait_trace.walking_intervals)
    assert m["walking_s"] > 0 and m["swing_air_share"] == pytest.approx(1.0)  # swing foot up all the time
    assert m["n_steps"] == 2 and m["distance_walked_m"] == pytest.approx(1.5)


def test_swing_air_is_read_from_the_contact_flags():
    walk = [(1.0, 1.2), (1.9, 2.5)]  # TRACE's stance-leg air spells from 1 s on: legs 0, 3 (1.9-2.0) and 2
    walking, air = lm.walking_and_swing_air_s(T, np.zeros(len(T), bool), TRACE, 1.0)  # never touched the ground
    assert walking == pytest.approx(sum(b - a for a, b in walk), abs=1e-9)
    assert air == pytest.approx(walking, abs=1e-9)  # in the air all the time, though it never lifted off
    c = np.zeros(len(T), bool)
    c[(T >= 2.0) & (T < 2.2)] = True  # down for 0.2 s of the second interval
    assert lm.walking_and_swing_air_s(T, c, TRACE, 1.0)[1] == pytest.approx(walking - 0.2, abs=1e-9)
    assert lm.walking_and_swing_air_s(T, np.ones(len(T), bool), TRACE, 1.0)[1] == 0.0


def _row(fallen=False, final=0.03, touched=0.0, walking=4.0, air=4.0, moving=0.1):
    return {
        "metrics": {
            "fallen": fallen,
            "final_error_m": final,
            "swing_contact_after_lift_s": touched,
            "walking_s": walking,
            "swing_air_while_walking_s": air,
            "moving_error_mean_m": moving,
            "moving_error_rms_m": moving,
            "lag_s": 0.5,
            "swing_ground_contact_s": touched,
            "distance_walked_m": 2.0,
            "n_steps": 10,
        }
    }


def test_loco_success_and_summary_figures():
    assert loco_success(_row()["metrics"], 0.05)
    assert not loco_success(_row(final=0.06)["metrics"], 0.05)
    assert not loco_success(_row(touched=0.02)["metrics"], 0.05)
    assert not loco_success(_row(fallen=True)["metrics"], 0.05)
    assert not loco_success(_row(touched=None)["metrics"], 0.05)  # never lifted
    rows = [_row(), _row(touched=0.1, walking=6.0, air=2.0, moving=0.3), _row(fallen=True, moving=9.0)]
    f = loco_figures(rows, 0.05)
    assert f["success_rate"] == pytest.approx(1 / 3) and f["n_success"] == 1
    assert f["moving_error_mean_m_mean"] == pytest.approx(0.2, abs=1e-12)  # the fallen episode is left out
    assert f["swing_air_share"] == pytest.approx(6.0 / 10.0, abs=1e-12)  # pooled over walking time
    assert f["n_walked_episodes"] == 2 and f["n_four_legged_episodes"] == 1  # 2 of 6 s with the foot up
    lo, hi = f["swing_air_share_ci95"]
    assert lo <= 0.6 <= hi and 2 / 6 - 1e-9 <= lo and hi <= 1.0 + 1e-9


def test_carried_without_touch_between_lift_and_drop():
    c = np.ones(len(T), bool)
    c[T >= 1.0] = False
    released = T >= 8.0
    assert carried_without_touch(T, c, released) == (True, 0.0)
    c2 = c.copy()
    c2[(T >= 8.5) & (T < 9.0)] = True  # after the drop: allowed
    assert carried_without_touch(T, c2, released)[0]
    c2[(T >= 4.0) & (T < 4.2)] = True  # while carrying: not allowed
    ok, touched = carried_without_touch(T, c2, released)
    assert not ok and touched == pytest.approx(0.2, abs=1e-9)
    assert carried_without_touch(T, np.ones(len(T), bool), released) == (False, None)  # never lifted


def test_walk_through_success():
    door = np.radians(np.clip(T * 20, 0, 85))  # 60 deg reached at 3 s
    past = np.clip(T - 5.0, -1.0, 1.0) * 0.8  # base 0.5 m past the door plane at 5.625 s, 0.8 at the end
    out = walk_through_success(T, door, past, np.radians(60), 0.5)
    assert out.success and out.time_to_success_s == pytest.approx(5.64, abs=DT)
    assert not walk_through_success(T, np.minimum(door, np.radians(55)), past, np.radians(60), 0.5).success
    assert not walk_through_success(T, door, past * 0.5, np.radians(60), 0.5).success
