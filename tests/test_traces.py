"""Per-episode traces (base path and footholds): extraction, the harness's rows, and the figures drawn from them."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

from pedibench.core.frames import ControlFrame
from pedibench.harness.episode import EpisodeRecord, contact_edges, episode_trace, footholds
from pedibench.harness.experiment import EXPERIMENTS_DIR, load_experiment
from pedibench.harness.gait_trace import base_travel_m, trace_base_xy, walking_intervals
from pedibench.harness.results import ResultsTable, RowKey, atomic_write_json, dumps
from pedibench.harness.sweep import run_experiment
from pedibench.report.figures.check import layout_problems
from pedibench.report.figures.data import WALK_MIN_TRAVEL_M, load_run, row_trace, trace_footholds, walked
from pedibench.report.figures.registry import draw_extras, draw_run, figures_markdown, plot_run
from pedibench.report.summary import summarize

REPO_RESULTS = Path(__file__).resolve().parent.parent / "results"

# Leg 0 stands throughout; leg 1 lifts at sample 2 and lands at 5; leg 2 starts in the air and lands at 3;
# leg 3 flickers (off for one sample at 6) and lands again at 7.
CONTACT = np.array(
    [
        [1, 1, 0, 1],
        [1, 1, 0, 1],
        [1, 0, 0, 1],
        [1, 0, 1, 1],
        [1, 0, 1, 1],
        [1, 1, 1, 1],
        [1, 1, 1, 0],
        [1, 1, 1, 1],
    ],
    bool,
)


def _planted_record(yaw_rad: float = 0.0, origin=(0.0, 0.0, 0.5)) -> EpisodeRecord:
    k, n_legs = CONTACT.shape
    t = 0.02 * np.arange(k)
    # in the control frame: the base walks +x at 1 m/s, foot `leg` at x = k + leg/10, y = -leg
    base_c = np.c_[t, np.zeros(k), np.zeros(k)]
    feet_c = np.stack([np.c_[np.arange(k) + leg / 10, -leg * np.ones(k), np.zeros(k)] for leg in range(n_legs)], 1)
    frame = ControlFrame(np.array(origin, float), yaw_rad)
    R = frame.rotation_control_to_world
    base_w = base_c @ R.T + frame.origin_world
    feet_w = feet_c @ R.T + frame.origin_world
    return EpisodeRecord(
        t_s=t,
        swing_foot_world=feet_w[:, 1],
        target_world=np.zeros((k, 3)),
        base_pos_world=base_w,
        feet_world=feet_w,
        foot_contact=CONTACT,
        compute_s=np.zeros(k),
        fallen=False,
        fall_time_s=None,
        info_counts={},
        n_calls=k,
        control=frame,
        swing_index=1,
    )


def test_contact_edges_and_footholds_on_a_planted_contact_sequence():
    down, up = contact_edges(CONTACT)
    assert [d.tolist() for d in down] == [[], [5], [3], [7]]  # a foot in contact at the start has no touchdown
    assert [u.tolist() for u in up] == [[], [2], [], [6]]
    xy = np.stack([np.c_[np.arange(8) * 1.0, np.full(8, leg)] for leg in range(4)], 1)  # (K, legs, 2)
    got = footholds(CONTACT, xy)
    assert [g.tolist() for g in got] == [[], [[5.0, 1.0]], [[3.0, 2.0]], [[7.0, 3.0]]]


def test_trace_is_in_the_control_frame_and_samples_every_tenth_of_a_second():
    yaw = 0.7
    tr = episode_trace(_planted_record(yaw_rad=yaw, origin=(1.0, -2.0, 0.5)), dt_s=0.1)
    assert tr["frame"] == "control" and tr["swing_leg"] == 1
    # 20 ms samples: every 5th one (t = 0, 0.1) and the last (0.14)
    np.testing.assert_allclose(tr["t_s"], [0.0, 0.1, 0.14], atol=1e-9)
    # the rotation and offset are undone: the base walks along the control x axis
    np.testing.assert_allclose(tr["base_xy_m"], [[0.0, 0.0], [0.1, 0.0], [0.14, 0.0]], atol=1e-3)
    assert tr["touchdown"][0] == []
    np.testing.assert_allclose(tr["touchdown"][1], [[0.1, 5.1, -1.0]], atol=1e-3)  # [t, x, y] at sample 5
    np.testing.assert_allclose(tr["touchdown"][2], [[0.06, 3.2, -2.0]], atol=1e-3)
    np.testing.assert_allclose(tr["liftoff_t_s"][1], [0.04], atol=1e-9)
    np.testing.assert_allclose(tr["feet_xy_start_m"][3], [0.3, -3.0], atol=1e-3)
    assert json.loads(dumps(tr)) == tr  # plain JSON as stored


def test_walking_intervals_skip_the_swing_leg_and_contact_flickers():
    tr = {
        "t_s": [0.0, 5.0],
        "swing_leg": 1,
        "liftoff_t_s": [[1.0, 1.5], [0.5], [1.2, 4.0], [3.0]],
        "touchdown": [[[1.2, 0, 0], [1.7, 0, 0]], [[3.9, 0, 0]], [[1.4, 0, 0]], [[3.02, 0, 0]]],
    }
    # leg 1 (swing) is ignored; leg 3's 20 ms spell is a flicker; leg 2's last spell runs to the end (5 s);
    # 1.0-1.2, 1.2-1.4 and 1.5-1.7 merge (gaps < 0.3 s)
    assert walking_intervals(tr, min_air_s=0.06, merge_gap_s=0.3) == [(1.0, 1.7), (4.0, 5.0)]


def test_an_episode_walked_only_when_it_stood_moved_and_every_stance_foot_stepped():
    tr = _walk_trace(np.array([1.0, 0.0]), 6.0, (1.0, 5.0))
    ok = {"metrics": {"fallen": False}, "trace": tr}
    assert walked(ok)
    assert not walked({**ok, "metrics": {"fallen": True}})  # a fall carries the base away too
    assert not walked({**ok, "trace": _walk_trace(np.array([0.2, 0.0]), 6.0, (1.0, 5.0))})  # 0.2 m < 0.3 m
    slid = {**tr, "touchdown": [tr["touchdown"][0][:1], *tr["touchdown"][1:]]}  # leg 0 (stance) stepped once
    assert not walked({**ok, "trace": slid})
    only_swing = {**tr, "touchdown": [tr["touchdown"][0], [], *tr["touchdown"][2:]]}  # leg 1 is the swing leg
    assert walked({**ok, "trace": only_swing})
    assert not walked({"metrics": {"fallen": False}})  # no trace: old rows


EXP = """
name = "trace_test"
kind = "tracking"
[episode]
duration_s = 0.6
settle_s = 0.2
[targets]
sampler = "box"
low = [0.5, -0.3, -0.3]
high = [0.6, -0.2, -0.2]
n = 1
[[scenario]]
name = "flat"
"""


def test_the_harness_stores_a_trace_in_each_row_and_it_round_trips(tmp_path):
    p = tmp_path / "e.toml"
    p.write_text(EXP)
    run_dir = run_experiment(load_experiment(str(p)), ["stand"], tmp_path, workers=1, progress=False)
    (row,) = ResultsTable(run_dir / "results.jsonl", read_only=True).rows()
    tr = row_trace(row)
    assert tr is not None and tr["frame"] == "control"
    assert len(tr["t_s"]) == len(tr["base_xy_m"]) >= 6  # 0.6 s at 10 Hz, plus the last sample
    assert np.all(np.diff(tr["t_s"]) > 0) and abs(tr["t_s"][-1] - row["metrics"]["duration_s"]) < 0.011
    assert len(tr["touchdown"]) == len(tr["liftoff_t_s"]) == 4
    np.testing.assert_allclose(tr["base_xy_m"][0], [0.0, 0.0], atol=1e-3)  # the control frame's origin
    assert base_travel_m(tr) < 0.05  # standing
    reopened = [r["trace"] for r in ResultsTable(run_dir / "results.jsonl").rows()]
    assert reopened == [tr]


def test_rows_without_a_trace_still_load_and_draw_nothing_extra(tmp_path):
    d = json.loads(json.dumps(_far_definition()))
    rows = [_row("far_range_tracking", "wbc_qp", "flat", 0, [1.0, 0.0, 0.0], None, False)]
    run = _write(tmp_path / "far_range_tracking", d, rows)
    assert row_trace(rows[0]) is None
    assert draw_run(run) is not None and draw_extras(run) == {}


# ------------------------------------------------------------------------------ figures from a fake table


def _far_definition() -> dict:
    import tomllib

    raw = tomllib.loads((EXPERIMENTS_DIR / "far_range_tracking.toml").read_text())
    raw.pop("quick", None)
    return raw


def _walk_trace(goal_xy, duration_s: float, walk_s: tuple[float, float], swing_leg: int = 1) -> dict:
    """A trot toward ``goal_xy`` between ``walk_s``: the base moves, each leg steps every 0.4 s."""
    t = np.round(np.arange(0.0, duration_s + 1e-9, 0.1), 2)
    frac = np.clip((t - walk_s[0]) / (walk_s[1] - walk_s[0]), 0, 1)
    base = np.outer(frac, goal_xy)
    nominal = np.array([[0.36, 0.25], [0.36, -0.25], [-0.36, 0.25], [-0.36, -0.25]])
    touch, lift = [], []
    for leg in range(4):
        ups = np.arange(walk_s[0] + 0.2 * (leg % 2), walk_s[1], 0.4)
        downs = ups + 0.18
        f = np.clip((downs - walk_s[0]) / (walk_s[1] - walk_s[0]), 0, 1)
        xy = np.outer(f, goal_xy) + nominal[leg]
        lift.append(np.round(ups, 2).tolist())
        touch.append(np.round(np.c_[downs, xy], 3).tolist())
    return {
        "frame": "control",
        "t_s": t.tolist(),
        "base_xy_m": np.round(base, 3).tolist(),
        "touchdown": touch,
        "liftoff_t_s": lift,
        "feet_xy_start_m": nominal.tolist(),
        "swing_leg": swing_leg,
    }


def _row(exp, ctrl, sc, e, target, trace, fallen, series=None) -> dict:
    row = {
        "key": RowKey(exp, ctrl, sc, e, 0).as_dict(),
        "metrics": {
            "final_error_m": None if fallen else 0.03,
            "fallen": fallen,
            "stance_kept": True,
            "base_displacement_m": 0.0,
            "base_height_change_m": 0.0,
            "stance_foot_slip_m": 0.0,
            "compute_us_median": 50.0,
            "info_counts": {},
        },
        "params": {},
        "target": target,
        "error": None,
    }
    if trace is not None:
        row["trace"] = trace
    if series is not None:
        row["series"] = series
    return row


def _write(run_dir: Path, d: dict, rows: list[dict]):
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "results.jsonl").write_text("".join(dumps(r) + "\n" for r in rows))
    atomic_write_json(run_dir / "provenance.json", {"config": {"experiment": d}})
    atomic_write_json(run_dir / "summary.json", summarize(d, rows, None))
    return load_run(run_dir)


@pytest.fixture()
def fake_root(tmp_path) -> Path:
    rng = np.random.default_rng(3)
    far = _far_definition()
    rows = []
    for e in range(6):
        sc = "flat" if e < 3 else f"rough_s{e - 2}"
        tgt = [float(rng.uniform(0.5, 2.0)), float(rng.uniform(-1.0, 1.0)), 0.0]
        goal = np.array(tgt[:2]) - [0.6, -0.2]
        rows.append(_row("far_range_tracking", "mpc_wbc", sc, e, tgt, _walk_trace(goal, 12.0, (2.0, 8.0)), e == 4))
        still = _walk_trace(np.zeros(2), 12.0, (2.0, 2.1))
        rows.append(_row("far_range_tracking", "wbc_qp", sc, e, tgt, still, False))
    _write(tmp_path / "far_range_tracking", far, rows)

    import tomllib

    step = tomllib.loads((EXPERIMENTS_DIR / "step_response.toml").read_text())
    step["scenario"] = step["scenario"][:2]
    rows = []
    for sc in ("flat", "rough_s1"):
        for e, tgt in enumerate(step["targets"]["points"]):
            walk = e == 1
            tr = _walk_trace(np.array([1.0, -0.2]) if walk else np.zeros(2), 8.0, (1.5, 5.0) if walk else (1.0, 1.1))
            t = np.linspace(0, 8, 201)
            err = np.where(t < 1, 0.0, np.interp(t, [1, 5.5, 8], [1.2 if walk else 0.3, 0.03, 0.02]))
            series = {"t_s": t.tolist(), "error_m": err.tolist()}
            rows.append(_row("step_response", "mpc_wbc", sc, e, tgt, tr, False, series))
            rows.append(_row("step_response", "wbc_qp", sc, e, tgt, None, False, series))
    _write(tmp_path / "step_response", step, rows)
    return tmp_path


def test_walking_figures_are_drawn_from_the_rows_and_pass_the_layout_check(fake_root):
    far, step = load_run(fake_root / "far_range_tracking"), load_run(fake_root / "step_response")
    figs = {**draw_extras(far), **draw_extras(step)}
    assert set(figs) == {"far_range_tracking_paths", "step_response_walking"}
    for name, fig in figs.items():
        assert layout_problems(fig) == [], name
    paths = figs["far_range_tracking_paths"]
    drawn = {a.get_gid() for a in paths.findobj(lambda x: (x.get_gid() or "").startswith("ctrl="))}
    # both controllers with traces, on both grounds; the paths end where the traces end
    assert drawn == {f"ctrl={c};terrain={t}" for c in ("mpc_wbc", "wbc_qp") for t in ("flat", "rough")}
    lines = [a for a in paths.findobj(lambda x: x.get_gid() == "ctrl=mpc_wbc;terrain=flat")]
    ends = sorted(tuple(np.round(ln.get_xydata()[-1], 3)) for ln in lines)
    want = sorted(tuple(np.round(trace_base_xy(row_trace(r))[-1], 3)) for r in far.rows_of("mpc_wbc", "flat"))
    assert ends == want
    # the step-response figure has one row of panels: only mpc_wbc walks (wbc_qp has no trace)
    walking = figs["step_response_walking"]
    assert len(walking.axes) == 2
    spans = [p for p in walking.axes[1].patches if p.get_alpha() == 0.15]
    flat_far = next(r for r in step.rows_of("mpc_wbc", "flat") if r["key"]["episode"] == 1)
    assert len(spans) == len(walking_intervals(row_trace(flat_far))) == 1
    x0, x1 = spans[0].get_x(), spans[0].get_x() + spans[0].get_width()
    assert x0 == pytest.approx(1.5, abs=1e-6) and x1 == pytest.approx(4.98, abs=0.25)
    for f in figs.values():
        plt.close(f)


def test_plot_run_writes_the_walking_figures_and_summary_md_lists_them(fake_root):
    for name in ("far_range_tracking", "step_response"):
        written = {p.name for p in plot_run(fake_root / name)}
        extra = {"far_range_tracking": "paths", "step_response": "walking"}[name]
        assert {f"{name}_{extra}.png", f"{name}_{extra}.pdf", f"{name}.png"} <= written
    md = figures_markdown(fake_root)
    assert "far_range_tracking/far_range_tracking_paths.png" in md
    assert "step_response/step_response_walking.png" in md


def test_footholds_in_a_fake_trace_are_what_the_figure_reads():
    tr = _walk_trace(np.array([1.0, 0.0]), 6.0, (1.0, 5.0))
    got = trace_footholds(tr)
    assert len(got) == 4 and all(g.shape[1] == 2 for g in got)
    np.testing.assert_allclose(got[0][0], np.array(tr["touchdown"][0][0][1:]), atol=1e-12)
    assert base_travel_m(tr) == pytest.approx(1.0, abs=1e-3) and base_travel_m(tr) >= WALK_MIN_TRAVEL_M


@pytest.mark.parametrize("name", ["far_range_tracking", "step_response"])
def test_committed_walking_figures_pass_the_layout_check(name):
    d = REPO_RESULTS / name
    if not (d / "summary.json").exists():
        pytest.skip("no committed results")
    figs = draw_extras(load_run(d))
    for n, fig in figs.items():
        assert layout_problems(fig) == [], n
        plt.close(fig)


def test_stepping_needs_a_foothold_that_moved_not_a_touchdown_in_place():
    from pedibench.report.summary import MIN_STEP_M, stepped

    tr = _walk_trace(np.array([1.0, 0.0]), 6.0, (1.0, 5.0))
    assert stepped({"trace": tr})
    # rough ground: every stance foot re-touches twice where it stood (a landing bounce), 1 cm off
    start = tr["feet_xy_start_m"]
    bounce = [[[0.5, x + 0.01, y], [0.7, x, y + 0.01]] for x, y in start]
    assert 0.015 < MIN_STEP_M and not stepped({"trace": {**tr, "touchdown": bounce}})
    # one foothold that lands 5 cm away counts, for that foot
    moved = [[*td[:1], [0.9, td[1][1] + 0.05, td[1][2]]] for td in bounce]
    assert stepped({"trace": {**tr, "touchdown": moved}})
    # a row traced before the start footprint was kept: the touchdown count alone
    old = {k: v for k, v in tr.items() if k != "feet_xy_start_m"}
    assert stepped({"trace": {**old, "touchdown": bounce}})
