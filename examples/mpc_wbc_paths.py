"""Top view of ``mpc_wbc``'s base paths and footholds, and its far step response.

Runs the far step-response target (1.6, -0.4, -0.1) and the first N far-range targets on flat
ground, then draws (1) a top view of the base paths, the footholds (touchdown points, from the
recorded foot contacts) and the targets, and (2) the foot error against time of the step response,
with the walking phase shaded. About 15 s of CPU per episode.

    python examples/mpc_wbc_paths.py --out mpc_wbc_paths.png [--n-far 6]
"""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pedibench.controller import make_controller  # noqa: E402
from pedibench.episode import EpisodeSpec, run_episode  # noqa: E402
from pedibench.experiment import load_experiment  # noqa: E402
from pedibench.robot_model import load_robot  # noqa: E402
from pedibench.world import Simulator  # noqa: E402


def footholds(rec) -> list[np.ndarray]:
    """Per leg, (k, 2) world xy of the touchdowns (contact rising edges) in an episode record."""
    c = rec.foot_contact
    out = []
    for leg in range(c.shape[1]):
        down = np.flatnonzero(c[1:, leg] & ~c[:-1, leg]) + 1
        out.append(rec.feet_world[down, leg, :2])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="mpc_wbc_paths.png")
    ap.add_argument("--n-far", type=int, default=6, help="far-range targets to draw (0-40)")
    args = ap.parse_args()
    robot = load_robot("anymal_c")
    exp = load_experiment("far_range_tracking")
    nominal = load_experiment("step_response").nominal_swing_foot_control(robot)
    far = (1.6, -0.4, -0.1)
    specs = [("step response", EpisodeSpec(duration_s=8.0, targets=((0.0, tuple(nominal)), (1.0, far))))]
    for _, i, spec, tgt in exp.episodes(robot, 0)[: args.n_far]:
        specs.append((f"far {i}: {np.round(tgt, 2).tolist()}", spec))
    fig, (top, err) = plt.subplots(1, 2, figsize=(13, 6))
    colours = plt.cm.tab10(np.linspace(0, 1, 10))
    for k, (label, spec) in enumerate(specs):
        sim = Simulator(spec.world, spec.disturbances)
        rec = run_episode(sim, make_controller("mpc_wbc", robot), spec)
        col = colours[k % 10]
        top.plot(rec.base_pos_world[:, 0], rec.base_pos_world[:, 1], "-", color=col, label=label)
        for leg, pts in enumerate(footholds(rec)):
            top.plot(pts[:, 0], pts[:, 1], "x^os"[leg], color=col, ms=4, alpha=0.6)
        top.plot(*rec.target_world[-1, :2], "*", color=col, ms=14, mec="k")
        print(f"{label}: final error {rec.error_m[-1]:.3f} m, fallen {rec.fallen}", flush=True)
        if k == 0:
            err.plot(rec.t_s, rec.error_m, "k-")
            moving = np.r_[0.0, np.linalg.norm(np.diff(rec.base_pos_world[:, :2], axis=0), axis=1) / np.diff(rec.t_s)]
            walking = ~rec.foot_contact.all(axis=1) & (moving > 0.05)
            for t0, t1 in zip(rec.t_s[:-1][walking[:-1]], rec.t_s[1:][walking[:-1]], strict=True):
                err.axvspan(t0, t1, color="tab:orange", alpha=0.15, lw=0)
    top.set_aspect("equal")
    top.set_xlabel("x [m] (world)")
    top.set_ylabel("y [m] (world)")
    top.set_title("base paths, footholds (x LF, ^ RF, o LH, s RH) and targets (*)")
    top.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.12), ncol=2)
    err.set_xlabel("time [s]")
    err.set_ylabel("foot error [m]")
    err.set_title("far step response (1.6, -0.4, -0.1) at t = 1 s; shaded: stepping")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110, bbox_inches="tight")
    print("wrote", args.out)


if __name__ == "__main__":
    main()
