"""``pedibench reproduce``: every experiment x every controller -> tables, figures, SUMMARY.md.

``stand_still`` is run with ``stand`` alone, and ``stand`` (which holds a pose and
tracks nothing) runs nothing else; every other available controller runs every
other experiment.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from pedibench.controller import available_controllers, make_controller, registry
from pedibench.errors import PedibenchError
from pedibench.experiment import list_experiments, load_experiment
from pedibench.plots import plot_run
from pedibench.results import atomic_write_text
from pedibench.robot_model import load_robot
from pedibench.robot_spec import DEFAULT_ROBOT
from pedibench.summary import write_summary
from pedibench.sweep import run_experiment


def controllers_for(experiment: str, ctrls: list[str]) -> list[str]:
    if experiment == "stand_still":
        return [c for c in ctrls if c == "stand"]
    return [c for c in ctrls if c != "stand"]


# The paper's numbers (simulation unless marked), for the comparison table.
PAPER = {
    "close_range_mean_error_m": "learned 0.037 (real robot 0.057); fixed-base IK 0.041 (reachable part)",
    "far_range_mean_error_m": "learned 0.043",
    "workspace": "Fig. 6, no counts given",
    "push": "132 N on the real base: displacement <= 0.1 m, error +0.06 m",
    "slippery": "real robot stays up on a wet whiteboard",
    "payload": "2.0 kg backpack carried (real robot)",
}


def reproduce(
    out: Path,
    quick: bool = True,
    controllers: list[str] | None = None,
    workers: int | None = None,
    seed: int = 0,
    experiments: list[str] | None = None,
    rerun: tuple[str, ...] = (),
) -> Path:
    skipped: dict[str, str] = {}
    if controllers:
        ctrls = list(controllers)  # asked for by name: a controller that cannot be built is an error
    else:
        ctrls = []
        robot = load_robot(DEFAULT_ROBOT)
        entries = registry()  # entry points are loaded once, not per controller
        for c in available_controllers():
            if getattr(entries[c].factory, "requires_arg", False):
                continue  # e.g. onnx:PATH has nothing to run without a path
            try:
                make_controller(c, robot)
                ctrls.append(c)
            except PedibenchError as exc:  # e.g. no policy file yet: report it, run the others
                skipped[c] = str(exc)
                print(f"skipping controller {c}: {exc}", flush=True)
    if "stand" not in ctrls:
        ctrls = ["stand", *ctrls]
    exps = experiments or list_experiments()
    defs = [load_experiment(e, quick=quick) for e in exps]  # validate everything before running anything
    t_start = time.time()
    timings = {}
    for exp in defs:
        run_ctrls = controllers_for(exp.name, ctrls)
        if not run_ctrls:
            continue
        t0 = time.time()
        again = tuple(c for c in rerun if c in run_ctrls)
        run_dir = run_experiment(exp, run_ctrls, out, seed=seed, workers=workers, quick=quick, rerun=again)
        write_summary(run_dir)
        plot_run(run_dir)
        timings[exp.name] = time.time() - t0
        print(f"{exp.name}: {timings[exp.name]:.0f} s ({', '.join(run_ctrls)})", flush=True)
    md = summary_markdown(out, quick=quick, wall_s=time.time() - t_start, timings=timings, skipped=skipped)
    atomic_write_text(out / "SUMMARY.md", md)
    print(f"wrote {out / 'SUMMARY.md'} in {time.time() - t_start:.0f} s total")
    return out / "SUMMARY.md"


def _fmt(v, unit: str = "", digits: int = 4) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.{digits}f}{unit}"
    return f"{v}{unit}"


def _load(out: Path, name: str) -> dict:
    p = out / name / "summary.json"
    return json.loads(p.read_text()) if p.exists() else {"controllers": {}}


def summary_markdown(out: Path, quick: bool, wall_s: float, timings: dict, skipped: dict | None = None) -> str:
    s = {name: _load(out, name) for name in list_experiments()}
    ctrls = sorted({c for v in s.values() for c in v["controllers"]} - {"stand"})
    g = lambda exp, c, k: s[exp]["controllers"].get(c, {}).get(k)  # noqa: E731
    rows = []
    header = ["metric", *ctrls, "paper"]

    def row(label, vals, paper):  # noqa: E306
        rows.append([label, *vals, paper])

    row(
        "close-range mean error [m]",
        [_fmt(g("close_range_tracking", c, "mean_error_m")) for c in ctrls],
        "0.037 (learned), 0.041 (IK)",
    )
    row(
        "close-range median / p90 [m]",
        [
            f"{_fmt(g('close_range_tracking', c, 'median_error_m'))} / "
            f"{_fmt(g('close_range_tracking', c, 'p90_error_m'))}"
            for c in ctrls
        ],
        "–",
    )
    row(
        "close-range mean error, IK-reachable targets [m]",
        [_fmt(g("close_range_tracking", c, "reachable_mean_error_m")) for c in ctrls],
        "0.041 (IK)",
    )
    row(
        "close-range IK-reachable fraction",
        [_fmt(g("close_range_tracking", c, "reachable_fraction"), digits=2) for c in ctrls],
        "–",
    )
    row("close-range fall rate", [_fmt(g("close_range_tracking", c, "fall_rate"), digits=2) for c in ctrls], "–")
    row(
        "far-range mean error [m]", [_fmt(g("far_range_tracking", c, "mean_error_m")) for c in ctrls], "0.043 (learned)"
    )
    row("far-range fall rate", [_fmt(g("far_range_tracking", c, "fall_rate"), digits=2) for c in ctrls], "–")
    row(
        "workspace reached / samples",
        [
            f"{_fmt(g('close_range_workspace', c, 'n_reached'))}/{_fmt(g('close_range_workspace', c, 'n_samples'))}"
            for c in ctrls
        ],
        "Fig. 6",
    )
    row("workspace volume [m³]", [_fmt(g("close_range_workspace", c, "volume_m3")) for c in ctrls], "–")
    for d in ("+x", "-x", "+y", "-y"):
        row(
            f"base push survived {d} [N]",
            [_fmt((g("base_disturbance", c, "max_force_survived_n") or {}).get(d), digits=0) for c in ctrls],
            "≥ 132",
        )
    row(
        "base displacement at 132 N +x [m]",
        [_fmt((g("base_disturbance", c, "displacement_m_at_132n") or {}).get("+x")) for c in ctrls],
        "≤ 0.1",
    )
    row(
        "error increase at 132 N +x [m]",
        [_fmt((g("base_disturbance", c, "error_increase_m_at_132n") or {}).get("+x")) for c in ctrls],
        "0.06",
    )
    row(
        "slippery (μ 0.1): standing rate",
        [_fmt(g("slippery", c, "standing_rate"), digits=2) for c in ctrls],
        "stays up",
    )
    row(
        "slippery: max stance-foot slip [m]", [_fmt(g("slippery", c, "stance_foot_slip_m_max")) for c in ctrls], "slips"
    )
    row(
        "payload: mean error [m] / fall rate",
        [f"{_fmt(g('payload', c, 'mean_error_m'))} / {_fmt(g('payload', c, 'fall_rate'), digits=2)}" for c in ctrls],
        "2 kg carried",
    )
    for e, label in (("0", "close"), ("1", "far")):
        row(
            f"step response {label}: settling time to 0.05 m [s]",
            [
                _fmt(((g("step_response", c, "by_target") or {}).get(e) or {}).get("settling_time_s"), digits=2)
                for c in ctrls
            ],
            "–",
        )
    row(
        "compute per call, median [µs]",
        [_fmt(g("close_range_tracking", c, "compute_us_median"), digits=0) for c in ctrls],
        "–",
    )

    st = s["stand_still"]["controllers"].get("stand", {})
    lines = [
        "# pedibench results",
        "",
        f"Generated by `pedibench reproduce {'--quick' if quick else '--full'}` in {wall_s:.0f} s. "
        f"{'Quick run: small sample counts, numbers are indicative only. ' if quick else ''}"
        "Every number comes from the results files next to this one; the paper's numbers are from Isaac Gym "
        "on ANYmal D, ours from MuJoCo on ANYmal C (example-robot-data).",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
        *["| " + " | ".join(r) + " |" for r in rows],
        "",
        f"stand_still (stand controller, flat + rough, 10 s): max base height change "
        f"{_fmt(st.get('base_height_change_m_max'), ' m', 4)}, "
        f"max stance-foot slip {_fmt(st.get('stance_foot_slip_m_max'), ' m', 4)}, "
        f"fall rate {_fmt(st.get('fall_rate'), digits=2)}.",
        "",
        "Failed episodes (exceptions) per experiment: "
        + ", ".join(f"{k}: {sum(v.get('n_failed_episodes', 0) for v in s[k]['controllers'].values())}" for k in s),
        "",
        *(f"Controller `{c}` was not run: {why}" for c, why in (skipped or {}).items()),
        "",
        "Run time per experiment [s]: " + ", ".join(f"{k} {v:.0f}" for k, v in timings.items()),
        "",
        "Figures: " + ", ".join(f"[{k}]({k}/{k}.png)" for k in s if (out / k / f"{k}.png").exists()),
        "",
    ]
    return "\n".join(lines)
