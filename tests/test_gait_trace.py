"""harness/gait_trace.py: walking time, base travel and the swing foot in the air while walking, from a trace."""

import pytest

from pedibench.harness.gait_trace import air_spells, gait_figures, swing_air_while_walking_s
from pedibench.report.summary import summarize


def _trace(swing_down_s: tuple[float, float] | None) -> dict:
    """Stance legs 0, 2, 3 step in turn from 1 s to 3 s (0.2 s spells, gaps < 0.3 s: one interval);
    the swing leg 1 lifts at 0.5 s and, if ``swing_down_s``, stands on the ground in that window."""
    lift = {0: [1.0, 1.6, 2.2], 2: [1.2, 1.8, 2.4], 3: [1.4, 2.0, 2.6]}
    td = {leg: [[t + 0.2, 0.0, 0.0] for t in ups] for leg, ups in lift.items()}
    liftoff = {**lift, 1: [0.5]}
    td[1] = []
    if swing_down_s:
        td[1] = [[swing_down_s[0], 0.5, -0.2]]
        liftoff[1] = [0.5, swing_down_s[1]]
    return {
        "t_s": [0.0, 2.0, 6.0],
        "base_xy_m": [[0.0, 0.0], [0.5, 0.0], [1.2, 0.5]],
        "swing_leg": 1,
        "liftoff_t_s": [liftoff[k] for k in range(4)],
        "touchdown": [td[k] for k in range(4)],
    }


def test_a_three_legged_walk_keeps_the_swing_foot_up_the_whole_walking_time():
    walking, air = swing_air_while_walking_s(_trace(None))
    assert walking == pytest.approx(1.8, abs=1e-9)  # 1.0 s to 2.8 s
    assert air == pytest.approx(walking, abs=1e-9)


def test_a_swing_foot_put_down_while_walking_counts_only_its_air_time():
    walking, air = swing_air_while_walking_s(_trace((1.5, 2.4)))  # down 1.5-2.4 s of the 1.0-2.8 s walk
    assert walking == pytest.approx(1.8, abs=1e-9)
    assert air == pytest.approx(1.8 - 0.9, abs=1e-9)
    assert air_spells(_trace((1.5, 2.4)), 1) == [(0.5, 1.5), (2.4, 6.0)]  # the last spell runs to the end


def test_walking_is_counted_from_after_s_on():
    walking, air = swing_air_while_walking_s(_trace((1.5, 2.4)), after_s=2.0)
    assert walking == pytest.approx(0.8, abs=1e-9)
    assert air == pytest.approx(0.4, abs=1e-9)  # 2.4-2.8 s


def test_gait_figures_pool_the_episodes_and_say_none_without_walking():
    f = gait_figures([_trace(None), _trace((1.5, 2.4))])
    assert f["base_travel_m_mean"] == pytest.approx(1.3, abs=1e-9)  # |(1.2, 0.5)|
    assert f["walking_s_mean"] == pytest.approx(1.8, abs=1e-9)
    assert f["swing_air_while_walking"] == pytest.approx((1.8 + 0.9) / 3.6, abs=1e-9)
    # swing foot in the air for 1.8, 1.1 (0.61), 0.81 (0.45) and 0.3 (0.17) of the 1.8 s walk: the last two walk
    # on four legs (up for less than half)
    f = gait_figures([_trace(None), _trace((1.5, 2.2)), _trace((1.4, 2.39)), _trace((1.1, 2.6))])
    assert (f["n_walked_episodes"], f["n_four_legged_episodes"]) == (4, 2)
    still = {**_trace(None), "liftoff_t_s": [[], [0.5], [], []], "touchdown": [[], [], [], []]}
    assert gait_figures([still])["swing_air_while_walking"] is None
    short = {**_trace(None), "liftoff_t_s": [[1.0], [0.5], [], []], "touchdown": [[[1.3, 0, 0]], [], [], []]}
    assert gait_figures([short])["walking_s_mean"] == pytest.approx(0.3, abs=1e-9)
    assert gait_figures([short])["swing_air_while_walking"] is None  # 0.3 s of walking: a stumble, no share
    assert gait_figures([short])["n_walked_episodes"] == 0
    assert gait_figures([]) == {}


def test_a_tracking_summary_reports_the_gait_of_the_episodes_that_stood():
    def row(ep, fallen, trace):
        m = {
            "final_error_m": 0.1,
            "fallen": fallen,
            "stance_kept": False,
            "base_displacement_m": 1.0,
            "stance_foot_slip_m": 0.0,
            "base_height_change_m": 0.0,
            "compute_us_median": 1.0,
        }
        key = {"controller": "c", "episode": ep, "scenario": "flat", "seed": 0, "experiment": "far"}
        return {"key": key, "metrics": m, "trace": trace, "error": None}

    exp = {"name": "far", "kind": "tracking", "scenario": [{"name": "flat"}], "episode": {"settle_s": 2.0}}
    fallen_trace = {**_trace((1.5, 2.4)), "base_xy_m": [[0.0, 0.0], [5.0, 0.0]], "t_s": [0.0, 6.0]}
    s = summarize(exp, [row(0, False, _trace(None)), row(1, True, fallen_trace)], None)["controllers"]["c"]
    assert s["n_gait_episodes"] == 1 and s["swing_air_while_walking"] == pytest.approx(1.0, abs=1e-9)
    assert s["base_travel_m_mean"] == pytest.approx(1.3, abs=1e-9)
    assert (s["n_walked_episodes"], s["n_four_legged_episodes"]) == (1, 0)
