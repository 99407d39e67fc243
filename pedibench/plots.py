"""Figures drawn from results files alone: a plot never runs the simulator.

``plot_run(run_dir)`` draws the figures of one experiment run directory
(``summary.json``, ``results.jsonl``, ``oracles.json``) as PNG and PDF.
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pedibench.results import ResultsTable  # noqa: E402
from pedibench.summary import reached  # noqa: E402

# One colour per controller, everywhere.
_PALETTE = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#17becf"]
_KNOWN = ["learned", "fixed_base_ik", "wbc_qp", "placo_wbik", "stand"]
# Oracle layers (no simulation) are drawn as open circles, controllers as filled dots.
ORACLE_STYLE = {
    "fixed_base_ik": ("#ff7f0e", "fixed-base IK (kinematic)"),
    "placo_wbik": ("#bcbd22", "stance workspace (placo, static)"),
}
plt.rcParams.update({"font.size": 9, "axes.grid": True, "grid.alpha": 0.3, "figure.dpi": 120})


def color(controller: str) -> str:
    if controller in _KNOWN:
        return _PALETTE[_KNOWN.index(controller)]
    return _PALETTE[len(_KNOWN) + (sum(map(ord, controller)) % (len(_PALETTE) - len(_KNOWN)))]


def _save(fig, run_dir: Path, name: str) -> list[Path]:
    out = []
    fig.tight_layout()
    for ext in ("png", "pdf"):
        p = run_dir / f"{name}.{ext}"
        fig.savefig(p, bbox_inches="tight")
        out.append(p)
    plt.close(fig)
    return out


def _load(run_dir: Path):
    summary = json.loads((run_dir / "summary.json").read_text())
    rows = list(ResultsTable(run_dir / "results.jsonl", read_only=True).rows())
    o = run_dir / "oracles.json"
    oracles = json.loads(o.read_text()) if o.exists() else None
    prov = json.loads((run_dir / "provenance.json").read_text())
    return summary, rows, oracles, prov


def _by_ctrl(rows):
    d = defaultdict(list)
    for r in rows:
        d[r["key"]["controller"]].append(r)
    return dict(sorted(d.items()))


def _footprint(ax, prov, view: str) -> None:
    """Nominal feet (control frame) from the robot model's stance, as stored in provenance."""
    feet = prov.get("config", {}).get("footprint_control")
    if not feet:
        return
    f = np.array(feet)
    i, j = (0, 1) if view == "top" else (0, 2)
    poly = f[[0, 1, 3, 2, 0]]  # LF, RF, RH, LH
    ax.plot(poly[:, i], poly[:, j], "k-", lw=1, alpha=0.6, label="nominal footprint")
    ax.plot(f[:, i], f[:, j], "ks", ms=4)


def plot_tracking(run_dir: Path, summary, rows, oracles, prov) -> list[Path]:
    by = _by_ctrl(rows)
    fig, ax = plt.subplots(figsize=(5, 3.2))
    names = list(by)
    data = [
        [r["metrics"]["final_error_m"] for r in by[n] if r.get("metrics") and not r["metrics"]["fallen"]] for n in names
    ]
    pos = np.arange(len(names))
    for k, (n, d) in enumerate(zip(names, data, strict=True)):
        if d:
            ax.boxplot(
                [d],
                positions=[k],
                widths=0.5,
                patch_artist=True,
                boxprops={"facecolor": color(n), "alpha": 0.5},
                medianprops={"color": "k"},
            )
            ax.plot(
                np.full(len(d), k) + np.random.default_rng(0).uniform(-0.15, 0.15, len(d)), d, ".", color=color(n), ms=3
            )
        fr = summary["controllers"][n]["fall_rate"]
        ax.annotate(f"falls {fr:.0%}", (k, 0), xytext=(0, -24), textcoords="offset points", ha="center", fontsize=7)
    for key, v in (summary.get("paper") or {}).items():
        if key.endswith("mean_error_m"):
            ax.axhline(v, ls="--", lw=0.8, color="gray")
            ax.annotate(
                f"paper: {key.replace('_mean_error_m', '').replace('_', ' ')} {v:.3f} m",
                (len(names) - 0.5, v),
                fontsize=7,
                ha="right",
                va="bottom",
                color="gray",
            )
    ax.set_xticks(pos, names, rotation=15)
    ax.set_ylabel("final tracking error [m]")
    ax.set_title(summary["experiment"].replace("_", " "))
    ax.set_ylim(bottom=0)
    return _save(fig, run_dir, summary["experiment"])


def plot_workspace(run_dir: Path, summary, rows, oracles, prov) -> list[Path]:
    by = _by_ctrl(rows)
    tol = prov["config"]["experiment"].get("reach_tol_m", 0.05)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    targets = np.array(oracles["targets"]) if oracles else np.zeros((0, 3))
    for ax, view in zip(axes, ("top", "side"), strict=True):
        i, j = (0, 1) if view == "top" else (0, 2)
        if oracles:
            for name, mask in oracles["layers"].items():
                m = np.array(mask, bool)
                c, label = ORACLE_STYLE.get(name, ("#999999", name))
                o = summary.get("oracles", {}).get(name, {})
                vol = o.get("volume_m3")
                ax.scatter(
                    targets[m, i],
                    targets[m, j],
                    s=24,
                    facecolors="none",
                    edgecolors=c,
                    alpha=0.7,
                    marker="o",
                    lw=0.8,
                    label=f"{label}: {int(m.sum())}/{len(m)}" + (f", {vol:.3f} m³" if vol is not None else ""),
                )
        for n, rs in by.items():
            pts = np.array([r["target"] for r in rs if reached(r, tol)]).reshape(-1, 3)
            s = summary["controllers"][n]
            vol = s.get("volume_m3")
            ax.scatter(
                pts[:, i],
                pts[:, j],
                s=8,
                c=color(n),
                alpha=0.9,
                lw=0,
                label=f"{n} (simulated): {s.get('n_reached')}/{s.get('n_samples')}"
                + (f", {vol:.3f} m³" if vol is not None else ""),
            )
        _footprint(ax, prov, view)
        ax.set_xlabel("x (heading) [m]")
        ax.set_ylabel("y (left) [m]" if view == "top" else "z (up) [m]")
        ax.set_title(f"{'top' if view == 'top' else 'side'} view, control frame")
        ax.set_aspect("equal", adjustable="datalim")
    axes[1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1))
    fig.suptitle(f"close-range workspace: targets tracked within {tol:.2f} m with all stance feet in contact")
    return _save(fig, run_dir, summary["experiment"])


def plot_step_response(run_dir: Path, summary, rows, oracles, prov) -> list[Path]:
    by = _by_ctrl(rows)
    episodes = sorted({r["key"]["episode"] for r in rows})
    fig, axes = plt.subplots(1, len(episodes), figsize=(4.5 * len(episodes), 3.2), squeeze=False)
    labels = {0: "close target", 1: "far target"}
    for ax, e in zip(axes[0], episodes, strict=True):
        for n, rs in by.items():
            for r in rs:
                if r["key"]["episode"] == e and r.get("series"):
                    s = r["series"]
                    fell = r["metrics"]["fallen"]
                    ax.plot(s["t_s"], s["error_m"], color=color(n), label=n + (" (fell)" if fell else ""))
        tgt = next((r["target"] for r in rows if r["key"]["episode"] == e), None)
        ax.set_title(f"{labels.get(e, f'target {e}')} {np.round(tgt, 2).tolist() if tgt else ''}")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("tracking error [m]")
        ax.axhline(0.05, ls=":", color="gray", lw=0.8)
        ax.legend(fontsize=7)
    return _save(fig, run_dir, summary["experiment"])


def plot_disturbance(run_dir: Path, summary, rows, oracles, prov) -> list[Path]:
    by = _by_ctrl(rows)
    dirs: list[str] = sorted({d for r in rows if (d := (r.get("params") or {}).get("direction")) is not None})
    styles = dict(zip(["+x", "-x", "+y", "-y"], ["-", "--", "-.", ":"], strict=True))
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.4))
    base_err = {}
    for n, rs in by.items():
        for d in dirs:
            pts = sorted(
                ((r["params"]["force_n"], r) for r in rs if r["params"].get("direction") == d), key=lambda x: x[0]
            )
            f = np.array([p[0] for p in pts])
            ok = [p[1].get("metrics") and not p[1]["metrics"]["fallen"] for p in pts]
            disp = np.array(
                [p[1]["metrics"]["base_displacement_m"] if o else np.nan for p, o in zip(pts, ok, strict=True)]
            )
            err = np.array([p[1]["metrics"]["final_error_m"] if o else np.nan for p, o in zip(pts, ok, strict=True)])
            e0 = err[f == 0][0] if np.any(f == 0) else np.nan
            base_err[n] = e0
            ls = styles.get(d, "-")
            axes[0].plot(f, disp, ls, marker="o", ms=3, color=color(n), label=f"{n} {d}")
            axes[1].plot(f, err - e0, ls, marker="o", ms=3, color=color(n), label=f"{n} {d}")
            fails = f[~np.array(ok, bool)]
            if len(fails):
                axes[0].plot(fails[:1], [0], "x", color=color(n), ms=8)
    for ax in axes[:2]:
        ax.axvline(132, color="gray", ls="--", lw=0.8)
        ax.set_xlabel("constant base force [N]")
    axes[0].set_ylabel("base displacement [m]")
    axes[0].axhline(0.1, color="gray", ls=":", lw=0.8)
    axes[1].set_ylabel("error increase [m]")
    axes[1].axhline(0.06, color="gray", ls=":", lw=0.8)
    axes[0].set_title("base displacement (x: first fall)")
    axes[1].set_title("tracking error growth (paper at 132 N: 0.1 m, +0.06 m)")
    for n, rs in by.items():
        for r in rs:
            p = r.get("params") or {}
            if p.get("direction") == "+x" and p.get("force_n") == 132.0 and r.get("series"):
                axes[2].plot(r["series"]["t_s"], r["series"]["error_m"], color=color(n), label=n)
    axes[2].set_xlabel("time [s]")
    axes[2].set_ylabel("tracking error [m]")
    axes[2].set_title("132 N along +heading from t = 3 s")
    axes[1].legend(fontsize=6, ncol=2)
    axes[2].legend(fontsize=7)
    return _save(fig, run_dir, summary["experiment"])


def plot_by_param(run_dir: Path, summary, rows, oracles, prov) -> list[Path]:
    """Payload and slippery: error, falls and slip against the swept value."""
    by = _by_ctrl(rows)
    kind = summary["kind"]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.2))
    for n, rs in by.items():
        groups = defaultdict(list)
        for r in rs:
            p = r.get("params") or {}
            x = p.get("payload_kg", p.get("force_n", 0.0))
            label = p.get("direction", "")
            groups[label].append((x, r))
        for label, pts in groups.items():
            pts.sort(key=lambda t: t[0])
            xs = np.array([p[0] for p in pts])
            m = [p[1].get("metrics") for p in pts]
            fell = np.array([mm is None or mm["fallen"] for mm in m])
            err = np.array([np.nan if f else mm["final_error_m"] for mm, f in zip(m, fell, strict=True)], float)
            slip = np.array([np.nan if f else mm["stance_foot_slip_m"] for mm, f in zip(m, fell, strict=True)], float)
            ux = np.unique(xs)
            # One panel per (values, per-x aggregate): mean error, fall rate, max slip.
            panels: tuple[tuple[np.ndarray, Callable[[np.ndarray], float]], ...] = (
                (err, np.nanmean),
                (fell.astype(float), np.mean),
                (slip, np.nanmax),
            )
            for ax, (vals, agg) in zip(axes, panels, strict=True):
                ys = [agg(vals[xs == u]) if np.any(~np.isnan(vals[xs == u])) else np.nan for u in ux]
                ax.plot(ux, ys, "o-", color=color(n), ms=3, label=f"{n} {label}".strip())
    xl = "payload at the foot [kg]" if kind == "payload" else "force on the foot [N]"
    for ax, yl in zip(axes, ("mean final error [m]", "fall rate", "max stance-foot slip [m]"), strict=True):
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
    axes[1].set_ylim(-0.05, 1.05)
    axes[0].legend(fontsize=6)
    fig.suptitle(summary["experiment"].replace("_", " ") + (" (ground friction 0.1)" if kind == "slippery" else ""))
    return _save(fig, run_dir, summary["experiment"])


def plot_stand(run_dir: Path, summary, rows, oracles, prov) -> list[Path]:
    fig, ax = plt.subplots(figsize=(5, 3))
    by = _by_ctrl(rows)
    labels, h, slip = [], [], []
    for n, rs in by.items():
        for r in rs:
            m = r.get("metrics") or {}
            labels.append(f"{n}\n{r['key']['scenario']}")
            h.append(m.get("base_height_change_m") or np.nan)
            slip.append(m.get("stance_foot_slip_m") or np.nan)
    x = np.arange(len(labels))
    ax.bar(x - 0.2, np.array(h) * 1000, 0.4, label="base height change")
    ax.bar(x + 0.2, np.array(slip) * 1000, 0.4, label="max stance-foot slip")
    ax.axhline(10, color="gray", ls="--", lw=0.8, label="1 cm bound")
    ax.set_xticks(x, labels)
    ax.set_ylabel("[mm] after settling")
    ax.legend(fontsize=7)
    ax.set_title("stand still, 10 s")
    return _save(fig, run_dir, summary["experiment"])


PLOTTERS = {
    "workspace": plot_workspace,
    "step_response": plot_step_response,
    "disturbance": plot_disturbance,
    "payload": plot_by_param,
    "slippery": plot_by_param,
    "tracking": plot_tracking,
}


def plot_run(run_dir: str | Path) -> list[Path]:
    run_dir = Path(run_dir)
    summary, rows, oracles, prov = _load(run_dir)
    if not rows:
        return []
    fn = plot_stand if summary["experiment"] == "stand_still" else PLOTTERS[summary["kind"]]
    return fn(run_dir, summary, rows, oracles, prov)


def plot_tree(root: Path) -> list[Path]:
    """Every experiment run directory at or below ``root``."""
    dirs = [root] if (root / "summary.json").exists() else sorted(p.parent for p in root.glob("*/summary.json"))
    out: list[Path] = []
    for d in dirs:
        out += plot_run(d)
    return out
