"""Top view of ``mpc_wbc``'s base paths and footholds, and its far step response.

Runs the far step-response target (1.6, -0.4, -0.1) and the first N far-range targets on flat
ground, then draws (1) a top view of the base paths, the footholds (touchdown points, from the
recorded foot contacts) and the targets, and (2) the foot error against time of the step response,
with the walking phase shaded. About 15 s of CPU per episode. It stores each episode as the harness
does (``pedibench.harness.episode.episode_trace``) and draws with the functions behind ``pedibench plot``'s
``far_range_tracking_paths`` and ``step_response_walking`` figures, which draw the same from results.

    python examples/mpc_wbc_paths.py --out mpc_wbc_paths.png [--n-far 6]
"""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pedibench.control.protocol import make_controller  # noqa: E402
from pedibench.harness.episode import EpisodeSpec, episode_trace, run_episode  # noqa: E402
from pedibench.harness.experiment import load_experiment  # noqa: E402
from pedibench.report.figures.paths import draw_top_view, shade_walking  # noqa: E402
from pedibench.robots.model import load_robot  # noqa: E402
from pedibench.sim.world import Simulator  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="mpc_wbc_paths.png")
    ap.add_argument("--n-far", type=int, default=6, help="far-range targets to draw (0-40)")
    args = ap.parse_args()
    robot = load_robot("anymal_c")
    exp = load_experiment("far_range_tracking")
    nominal = load_experiment("step_response").nominal_swing_foot_control(robot)
    far = (1.6, -0.4, -0.1)
    specs = [("step response", far, EpisodeSpec(duration_s=8.0, targets=((0.0, tuple(nominal)), (1.0, far))))]
    flat = [ep for ep in exp.episodes(robot, 0) if ep[0].name == "flat"]
    for _, i, spec, tgt in flat[: args.n_far]:
        specs.append((f"far {i}: {np.round(tgt, 2).tolist()}", tuple(tgt), spec))
    fig, (top, err) = plt.subplots(1, 2, figsize=(13, 6))
    rows = []
    for k, (label, target, spec) in enumerate(specs):
        sim = Simulator(spec.world, spec.disturbances)
        rec = run_episode(sim, make_controller("mpc_wbc", robot), spec)
        # a results row as the harness stores it: the trace is in the control frame, like the targets
        row = {"target": list(target), "metrics": {"fallen": rec.fallen}, "trace": episode_trace(rec)}
        rows.append(row)
        print(f"{label}: final error {rec.error_m[-1]:.3f} m, fallen {rec.fallen}", flush=True)
        if k == 0:
            err.plot(rec.t_s, rec.error_m, "k-")
            shade_walking(err, row, "mpc_wbc")
    draw_top_view(top, rows, "mpc_wbc")
    top.set_aspect("equal")
    top.set_xlabel("x [m] (control frame: heading at start)")
    top.set_ylabel("y [m] (control frame)")
    top.set_title("base paths, footholds (grey dots) and targets (+)")
    err.set_xlabel("time [s]")
    err.set_ylabel("foot error [m]")
    err.set_title("far step response (1.6, -0.4, -0.1) at t = 1 s; shaded: stepping")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110, bbox_inches="tight")
    print("wrote", args.out)


if __name__ == "__main__":
    main()
