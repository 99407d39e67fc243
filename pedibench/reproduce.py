"""``pedibench reproduce``: every experiment x every controller -> tables, figures, SUMMARY.md.

``stand_still`` is run with ``stand`` alone, and ``stand`` (which holds a pose and
tracks nothing) runs nothing else; every other available controller runs every
other experiment.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from pedibench.control.protocol import available_controllers, controller_walks, make_controller, registry
from pedibench.core.errors import PedibenchError, ResultsFileError, read_json
from pedibench.fidelity.profile import IDEAL, Profile, load_profile
from pedibench.harness import timing as time_profile
from pedibench.harness.executors import make_executor
from pedibench.harness.experiment import MAX_EPISODES_PER_RUN, check_episode_budget, list_experiments, load_experiment
from pedibench.harness.lock import ResultsLock
from pedibench.harness.results import ResultsTable, atomic_write_text
from pedibench.harness.sweep import check_run_settings, run_experiment
from pedibench.report.figures.overview import plot_overview
from pedibench.report.figures.registry import figures_markdown, plot_run
from pedibench.report.summary import (
    ESTIMATE_LOST_M,
    PAPER_PAYLOAD_KG,
    PUSH_REFERENCE_N,
    payload_figures,
    push_reference_n,
    write_summary,
)
from pedibench.robots.model import load_robot
from pedibench.robots.spec import DEFAULT_ROBOT, get_robot_spec


def controllers_for(experiment: str, ctrls: list[str], needs_walking: bool = False, walkers=()) -> list[str]:
    """Who runs ``experiment``; a task scene that ``needs_walking`` runs only the ``walkers`` (``walks = True``)."""
    if experiment == "stand_still":
        return [c for c in ctrls if c == "stand"]
    return [c for c in ctrls if c != "stand" and (not needs_walking or c in walkers)]


def _walkers(ctrls: list[str], robot_name: str) -> set[str]:
    """The controllers that declare ``walks = True`` (pedibench.control.protocol.controller_walks)."""
    robot = load_robot(robot_name)
    return {c for c in ctrls if c != "stand" and controller_walks(make_controller(c, robot))}


# The paper's numbers (simulation unless marked), for the comparison table.
PAPER = {
    "close_range_mean_error_m": "learned 0.037 (real robot 0.057); fixed-base IK 0.041 (reachable part)",
    "far_range_mean_error_m": "learned 0.043",
    "workspace": "Fig. 6, no counts given",
    "push": "132 N on the real base: displacement <= 0.1 m, error +0.06 m",
    "slippery": "real robot stays up on a wet whiteboard",
    "payload": "2.0 kg backpack carried (real robot)",
}


def reproduce(out: Path, **options) -> Path:
    """Every experiment for every controller into ``out`` (``_reproduce``, whose keyword ``options`` these are),
    holding ``out``'s write lock (``pedibench.harness.lock``) throughout, so that a second ``reproduce`` into
    the same folder is refused before it writes anything; each table is locked by its own run as well."""
    check_run_settings(out, options.get("seed", 0), options.get("workers"))  # e.g. --out names a file
    with ResultsLock(Path(out)):
        return _reproduce(Path(out), **options)


def _reproduce(
    out: Path,
    quick: bool = True,
    controllers: list[str] | None = None,
    workers: int | None = None,
    seed: int = 0,
    experiments: list[str] | None = None,
    rerun: tuple[str, ...] = (),
    max_episodes: int = MAX_EPISODES_PER_RUN,
    videos: bool = False,
    executor: str = "local",
    address: str | None = None,
    profile: str | Profile | None = None,
    robot: str | None = None,
    timing: bool = False,
) -> Path:
    """``robot`` (default ``anymal_c``): every experiment runs on it, its lengths and masses scaled to it
    (``pedibench.harness.experiment.parse_experiment``); controllers that cannot be built for it are skipped
    with their reason in SUMMARY.md (the learned policy is trained for ANYmal C's joints).

    ``executor``/``address``: where the episodes run (``pedibench.harness.executors``), one session for all experiments.

    ``profile`` (default ``ideal``) applies to every experiment but ``sim_to_real`` and the headline experiments
    (``BOTH_PROFILES``), which are run twice, into two tables each (a table never mixes profiles): under ``ideal``
    into ``OUT/EXPERIMENT`` and under ``profile`` (``realistic`` when that is ideal) into
    ``OUT/EXPERIMENT.PROFILE``.

    ``timing``: measure where the time goes, per experiment, controller and phase (``pedibench.harness.timing``;
    local executor only), into ``OUT/timing.json`` and ``OUT/timing.md``, and print it.
    """
    check_run_settings(out, seed, workers)
    robot_name = robot or DEFAULT_ROBOT
    get_robot_spec(robot_name)  # an unknown robot fails before anything runs
    prof = load_profile(profile)
    other = load_profile("realistic") if prof.is_ideal else prof
    ex = make_executor(executor, workers=workers, address=address)  # an unknown name or missing extra fails now
    skipped: dict[str, str] = {}
    if controllers:
        ctrls = list(controllers)  # asked for by name: a controller that cannot be built is an error
    else:
        ctrls, skipped = _buildable_controllers(robot_name)
        for c, why in skipped.items():
            print(f"skipping controller {c}: {why}", flush=True)
    if "stand" not in ctrls:
        ctrls = ["stand", *ctrls]
    exps = experiments or list_experiments()
    defs = [load_experiment(e, quick=quick, robot=robot) for e in exps]  # validate everything before running anything
    for exp in defs:  # and their sizes (--max-episodes): a run too large is refused before any other runs
        check_episode_budget(exp, 1, max(1, len(controllers_for(exp.name, ctrls))), max_episodes)
    if videos:  # fail now, not after the run, if nothing can render
        from pedibench.media.video import select_gl_backend

        select_gl_backend()
    ran: dict[str, list[str]] = {}
    walking = [e for e in defs if e.scene is not None and e.scene.needs_walking]
    walkers = _walkers(ctrls, walking[0].robot) if walking else set()
    # task scenes a controller cannot attempt (it does not walk): listed as not applicable, not run
    not_applicable = {e.name: [c for c in controllers_for(e.name, ctrls) if c not in walkers] for e in walking}
    t_start = time.time()
    timings = {}
    if timing:
        time_profile.enable()
        time_profile.reset_profile(workers or os.cpu_count(), quick)
    try:
        ex.start()
        for exp in defs:
            needs_walking = exp.scene is not None and exp.scene.needs_walking
            run_ctrls = controllers_for(exp.name, ctrls, needs_walking, walkers)
            if not run_ctrls:
                continue
            t0 = time.time()
            again = tuple(c for c in rerun if c in run_ctrls)
            both = exp.name in BOTH_PROFILES
            runs = [(IDEAL, None), (other, f"{exp.name}.{other.name}")] if both else [(prof, None)]
            for run_profile, run_name in runs:
                run_dir = run_experiment(
                    exp,
                    run_ctrls,
                    out,
                    seed=seed,
                    workers=workers,
                    quick=quick,
                    rerun=again,
                    executor=ex,
                    profile=run_profile,
                    run_name=run_name,
                    max_episodes=max_episodes,
                )
                t_fig = time.perf_counter()
                write_summary(run_dir)
                plot_run(run_dir)
                if timing:
                    time_profile.PROFILE.add(run_dir.name, "(tables)", "figures", time.perf_counter() - t_fig)
            timings[exp.name] = time.time() - t0
            if timing:  # written after every experiment: an interrupted run keeps its profile so far
                time_profile.PROFILE.wall_s[exp.name] = timings[exp.name]
                time_profile.PROFILE.write(out / "timing.json")
            ran[exp.name] = run_ctrls
            print(f"{exp.name}: {timings[exp.name]:.0f} s ({', '.join(run_ctrls)})", flush=True)
    finally:
        ex.close()
        time_profile.enable(False)
    if ran:
        t_fig = time.perf_counter()
        plot_overview(out)  # out/overview.png: every controller at a glance
        if timing:
            time_profile.PROFILE.add("overview", "(tables)", "figures", time.perf_counter() - t_fig)
            time_profile.PROFILE.wall_s["overview"] = time.perf_counter() - t_fig
    if videos:
        from pedibench.media.video import reproduce_videos

        reproduce_videos(out, ran, seed=seed, quick=quick)
    # this run's labels and those of the tables already in `out` (from runs of other controllers)
    on_disk = _tables_not_applicable(out, robot_name)
    not_applicable = {
        n: sorted(set(not_applicable.get(n, [])) | set(on_disk.get(n, []))) for n in not_applicable.keys() | on_disk
    }
    path = _write_summary_md(
        out, quick, time.time() - t_start, timings, skipped, robot_name, prof, other.name, not_applicable
    )
    if timing:
        print(time_profile.PROFILE.markdown())
        (out / "timing.md").write_text(time_profile.PROFILE.markdown() + "\n")
        print(f"wrote {time_profile.PROFILE.write(out / 'timing.json')} and {out / 'timing.md'}")
    print(f"wrote {path} in {time.time() - t_start:.0f} s total")
    return path


_REPO_ROOT = Path(__file__).resolve().parents[1]


def _buildable_controllers(robot_name: str) -> tuple[list[str], dict[str, str]]:
    """Every registered controller that builds for the robot, and why each other one does not."""
    ctrls, skipped = [], {}
    robot_model = load_robot(robot_name)
    entries = registry()  # entry points are loaded once, not per controller
    for c in available_controllers():
        if getattr(entries[c].factory, "requires_arg", False):
            continue  # e.g. onnx:PATH has nothing to run without a path
        try:
            make_controller(c, robot_model)
            ctrls.append(c)
        except PedibenchError as exc:  # e.g. no policy file yet: report it, run the others
            # paths inside the checkout as the reader's (SUMMARY.md is committed; this machine's root is not)
            skipped[c] = str(exc).replace(f"{_REPO_ROOT}{os.sep}", "")
    return ctrls, skipped


def _write_summary_md(
    out: Path,
    quick: bool,
    wall_s: float | None,
    timings: dict,
    skipped: dict,
    robot_name: str,
    prof: Profile,
    other: str,
    not_applicable: dict[str, list[str]],
) -> Path:
    md = summary_markdown(
        out, quick=quick, wall_s=wall_s, timings=timings, skipped=skipped, robot=robot_name, other=other
    )
    if not prof.is_ideal:
        md += f"\nEvery table above ran under the fidelity profile `{prof.name}` ({prof.path}, docs/realism.md).\n"
    md += sim_to_real_block(out, other)
    md += scenes_block(out, not_applicable)
    md += videos_block(out)
    atomic_write_text(out / "SUMMARY.md", md)
    return out / "SUMMARY.md"


def table_dirs(out: Path) -> list[Path]:
    """The experiment tables in a reproduce folder: one per experiment, plus ``EXPERIMENT.PROFILE`` of those
    run under both profiles (``BOTH_PROFILES``)."""
    names = set(list_experiments())
    return sorted(
        d
        for d in out.iterdir()
        if d.is_dir() and (d / "results.jsonl").exists() and (d.name in names or _second_profile(d.name))
    )


def _second_profile(dir_name: str) -> str | None:
    """``PROFILE`` of a table folder ``EXPERIMENT.PROFILE`` of an experiment run under both profiles, else None."""
    exp, dot, other = dir_name.partition(".")
    return other if dot and exp in BOTH_PROFILES and other else None


def rebuild_summary(out: Path) -> Path:
    """Summaries, figures, overview and SUMMARY.md of a reproduce folder from its tables, simulating nothing.

    Mode (quick or full), robot and profile come from the tables' provenance.json; a folder whose
    tables disagree on them is refused, as a run would refuse to mix them in one table.
    """
    out = Path(out)
    if not out.is_dir():
        raise PedibenchError(f"--summary-only: {out} is not a results folder")
    dirs = table_dirs(out)
    if not dirs:
        raise PedibenchError(f"--summary-only: {out} holds no experiment table (no */results.jsonl)")
    modes: set[bool] = set()
    robots: set[str] = set()
    others: set[str] = set()
    profiles: dict[str, dict] = {}
    for d in dirs:
        cfg = read_json(d / "provenance.json").get("config")
        if not isinstance(cfg, dict):
            raise ResultsFileError(str(d / "provenance.json"), "no 'config' object (not written by pedibench run?)")
        modes.add(bool(cfg.get("quick")))
        robots.add((cfg.get("experiment") or {}).get("robot") or DEFAULT_ROBOT)
        prof_cfg = cfg.get("profile") or IDEAL.provenance()
        if second := _second_profile(d.name):
            others.add(second)
        # (an experiment of both profiles has its ideal table under its own name, whatever the others ran under)
        elif d.name not in BOTH_PROFILES or prof_cfg.get("digest") != IDEAL.digest():
            # the same profile by content: `run` records the default's file path, `reproduce` no path
            key = prof_cfg.get("digest") or prof_cfg.get("path") or prof_cfg.get("name", "ideal")
            profiles.setdefault(key, prof_cfg)
    names = set()
    if len(profiles) > 1:
        names = {f"{c.get('path') or c.get('name', 'ideal')} ({k})" for k, c in profiles.items()}
    mixes: tuple[tuple[str, set], ...] = (
        ("quick and full", modes),
        ("robots", robots),
        ("profiles", names),
        ("second-profile runs", others),
    )
    for what, seen in mixes:
        if len(seen) > 1:
            raise PedibenchError(f"--summary-only: the tables in {out} mix {what}: {sorted(map(str, seen))}")
    robot_name = robots.pop()
    first = next(iter(profiles.values()), None)
    prof = load_profile(first.get("path") or first.get("name", "ideal")) if first else IDEAL
    other = others.pop() if others else ("realistic" if prof.is_ideal else prof.name)
    for d in dirs:
        write_summary(d)
        plot_run(d)
    plot_overview(out)
    # "not run" lines say why a registered controller cannot be built here and now (a run records no
    # such list); tables made elsewhere may have been made with it
    ctrls, skipped = _buildable_controllers(robot_name)
    return _write_summary_md(
        out, modes.pop(), None, {}, skipped, robot_name, prof, other, _tables_not_applicable(out, robot_name)
    )


def _tables_not_applicable(out: Path, robot_name: str) -> dict[str, list[str]]:
    """Per walking task scene in ``out``, the controllers of its scene tables that cannot attempt it (they do
    not walk): from the tables on disk, so a run of some controllers keeps the labels of the others."""
    scenes = [d for d in table_dirs(out) if read_json(d / "summary.json").get("kind") == "scene"]
    # the controllers the scenes were run with, as reproduce chose them (not an experiment's own variants)
    in_scenes = sorted({c for d in scenes for c in read_json(d / "summary.json").get("controllers", {})})
    walking = [d.name for d in scenes if _needs_walking(d.name, robot_name)]
    walkers = _walkers(in_scenes, robot_name) if walking else set()
    return {n: [c for c in controllers_for(n, in_scenes) if c not in walkers] for n in walking}


def _needs_walking(name: str, robot_name: str) -> bool:
    exp = load_experiment(name, quick=True, robot=robot_name)
    return exp.scene is not None and exp.scene.needs_walking


SIM_TO_REAL = "sim_to_real"
# Run under ideal and under the second profile (realistic), into EXPERIMENT/ and EXPERIMENT.PROFILE/: SUMMARY.md
# shows the headline figures of these side by side (docs/realism.md).
HEADLINE_BOTH_PROFILES = (
    "close_range_tracking",
    "far_range_tracking",
    "step_response",
    "base_disturbance",
    "payload",
    "teleop_tracking",
)
BOTH_PROFILES = (SIM_TO_REAL, *HEADLINE_BOTH_PROFILES)


def estimate_lost_lines(summaries: dict[str, dict]) -> list[str]:
    """SUMMARY.md's episodes whose state estimate was lost (``n_estimate_lost``: the estimated base more than
    ``ESTIMATE_LOST_M`` from the true one at some time), per table and controller; none where no table estimates."""
    counts = {
        name: {c: v["n_estimate_lost"] for c, v in s["controllers"].items() if "n_estimate_lost" in v}
        for name, s in summaries.items()
    }
    counts = {name: cs for name, cs in counts.items() if cs}
    if not counts:
        return []
    per_table = "; ".join(
        f"{name}: " + (", ".join(f"{c} {n}" for c, n in sorted(cs.items()) if n) or "none")
        for name, cs in counts.items()
    )
    return [
        f"Lost state estimates (the estimated base more than {ESTIMATE_LOST_M:g} m from the true one at some time: "
        "the controller acted on a state that was not the robot's; the row's figures are the true ones, "
        f"docs/metrics.md) per table: {per_table}",
        "",
    ]


def diverged_lines(summaries: dict[str, dict]) -> list[str]:
    """SUMMARY.md's diverged episodes: the count per experiment, then each one listed (controller, scenario,
    episode, seed, time, reason), as summary.json keeps them. They are in no figure: they are not data."""
    counts = {k: sum(v.get("n_diverged_episodes", 0) for v in s["controllers"].values()) for k, s in summaries.items()}
    head = (
        "Diverged episodes (the simulation or a controller's output stopped being finite or physical; left out of "
        "every figure, docs/errors.md) per experiment: " + ", ".join(f"{k}: {n}" for k, n in counts.items())
    )
    listed = [
        f"- {k} / {c} / {d['scenario']} #{d['episode']} seed {d['seed']}: {d['reason']} at {d['time_s']:.4g} s: "
        f"{d['detail']}"
        for k, s in summaries.items()
        for c, v in s["controllers"].items()
        for d in v.get("diverged", [])
    ]
    return [head, *([""] + listed if listed else []), ""]


def _scenario_figures(run_dir: Path) -> dict[str, dict[str, dict]]:
    """controller -> scenario group (close, push+x, push-x, payload) -> mean figures, from the rows alone."""
    path = run_dir / "results.jsonl"
    if not path.exists():
        return {}
    acc: dict[str, dict[str, dict]] = {}
    for r in ResultsTable(path, read_only=True).rows():
        m = r.get("metrics")
        c, sc = r["key"]["controller"], r["key"]["scenario"]
        empty: dict = {"err": [], "fell": [], "est_foot": [], "est_base": [], "n_failed": 0}
        cell = acc.setdefault(c, {}).setdefault(sc, empty)
        if m is None:
            cell["n_failed"] = cell["n_failed"] + 1
            continue
        cell["fell"].append(bool(m["fallen"]))
        if not m["fallen"] and m.get("final_error_m") is not None:
            cell["err"].append(m["final_error_m"])
        for k, key in (("est_foot", "estimator_foot_error_final_m"), ("est_base", "estimator_base_error_max_m")):
            if m.get(key) is not None:
                cell[k].append(m[key])
    out: dict[str, dict[str, dict]] = {}
    for c, by_sc in acc.items():
        for sc, v in by_sc.items():
            out.setdefault(c, {})[sc] = {
                "mean_error_m": sum(v["err"]) / len(v["err"]) if v["err"] else None,
                "fall_rate": sum(v["fell"]) / len(v["fell"]) if v["fell"] else None,
                "n": len(v["fell"]),
                "n_failed": v["n_failed"],
                "estimator_foot_error_m": sum(v["est_foot"]) / len(v["est_foot"]) if v["est_foot"] else None,
                "estimator_base_error_max_m": max(v["est_base"]) if v["est_base"] else None,
            }
    return out


def scenes_block(out: Path, not_applicable: dict[str, list[str]]) -> str:
    """SUMMARY.md's task-scene table: per scene and controller, success rate with its Wilson
    interval, median time to success, median peak robot-object force and fall rate; "n/a" where the
    controller cannot attempt the scene (it does not walk)."""
    scenes = [n for n in list_experiments() if _load(out, n).get("kind") == "scene"]
    if not scenes:
        return ""
    s = {n: _load(out, n) for n in scenes}
    ctrls = sorted({c for v in s.values() for c in v["controllers"]} | {c for v in not_applicable.values() for c in v})

    def n_eps(n: str) -> int:
        return max((v.get("n_episodes") or 0 for v in s[n]["controllers"].values()), default=0)

    def cell(n: str, c: str) -> str:
        if c in not_applicable.get(n, []):
            return "n/a (does not walk)"
        f = s[n]["controllers"].get(c)
        if not f:
            return "–"
        rate = _fmt_ci(f.get("success_rate"), f.get("success_rate_ci95"), digits=2)
        t = _fmt(f.get("time_to_success_s"), " s", 1)
        cell = f"{rate}; {t}; {_fmt(f.get('peak_force_n'), ' N', 0)}; falls {_fmt(f.get('fall_rate'), digits=2)}"
        if f.get("carried_without_touch_rate") is not None:  # backpack_transport: carried with the foot up
            carried = _fmt_ci(f["carried_without_touch_rate"], f.get("carried_without_touch_rate_ci95"), digits=2)
            cell += f"; carried foot-up {carried}"
        if f.get("door_open_max_deg_median") is not None:  # door_walk_through: door opened, base past the door
            cell += f"; door {_fmt(f['door_open_max_deg_median'], '°', 0)}"
            cell += f", base {_fmt(f.get('base_past_door_m_median'), ' m', 2)} past it"
        return cell

    lines = [
        "",
        "## Task scenes",
        "",
        "The paper's real-robot demos as scored tasks (docs/scenes.md). Each cell: success rate [95 % Wilson]; "
        "median time to success; median peak robot-object contact force; fall rate; backpack_transport: the rate "
        "of episodes that carried the bag without the swing foot touching anything between lift and drop; "
        "door_walk_through: median largest door angle and base distance past the door plane at the end.",
        "",
        "| scene | " + " | ".join(ctrls) + " |",
        "|" + "---|" * (len(ctrls) + 1),
        *[f"| {n} ({n_eps(n)} episodes) | " + " | ".join(cell(n, c) for c in ctrls) + " |" for n in scenes],
        "",
    ]
    return "\n".join(lines)


def sim_to_real_block(out: Path, other: str) -> str:
    """SUMMARY.md's ideal-beside-realistic table of ``sim_to_real``; empty if it was not run."""
    ideal, real = _scenario_figures(out / SIM_TO_REAL), _scenario_figures(out / f"{SIM_TO_REAL}.{other}")
    if not ideal and not real:
        return ""
    ctrls = sorted((set(ideal) | set(real)) - {"stand"})
    scenarios = sorted({sc for d in (ideal, real) for c in d.values() for sc in c})

    def cell(d, c, sc, k, digits=4):
        return _fmt((d.get(c, {}).get(sc) or {}).get(k), digits=digits)

    lines = [
        "",
        f"## sim_to_real: ideal beside {other}",
        "",
        f"The same episodes under the `ideal` profile (exact state, ideal PD joints) and under `{other}` "
        "(docs/realism.md): mean final error of the episodes that stood [m] and fall rate, per scenario. "
        "`estimator foot error` is how far the controller's belief of the swing foot was from the truth over the "
        "final window (the estimator's share of the error); `base drift` the largest base-position error of the "
        "estimator in any episode. Paper (learned policy, close range): 0.037 m in simulation, 0.057 m on the "
        f"real robot. Tables: `{SIM_TO_REAL}/` and `{SIM_TO_REAL}.{other}/`; paired verdicts with "
        f"`pedibench compare {out}/{SIM_TO_REAL} {out}/{SIM_TO_REAL}.{other} -c CONTROLLER`.",
        "",
        f"| controller | scenario | error ideal | error {other} | falls ideal | falls {other} "
        "| estimator foot error | base drift | paper |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c in ctrls:
        for sc in scenarios:
            paper = "0.037 sim / 0.057 real" if (c == "learned" and sc == "close") else "–"
            lines.append(
                f"| {c} | {sc} | {cell(ideal, c, sc, 'mean_error_m')} | {cell(real, c, sc, 'mean_error_m')} | "
                f"{cell(ideal, c, sc, 'fall_rate', 2)} | {cell(real, c, sc, 'fall_rate', 2)} | "
                f"{cell(real, c, sc, 'estimator_foot_error_m')} | {cell(real, c, sc, 'estimator_base_error_max_m')} | "
                f"{paper} |"
            )
    return "\n".join(lines) + "\n"


def videos_block(out: Path) -> str:
    """SUMMARY.md's links to the GIFs in OUT/videos/ (``reproduce --videos``); empty if there are none."""
    from pedibench.media.video import videos_markdown

    block = videos_markdown(out)
    return f"\n{block}" if block else ""


def _fmt(v, unit: str = "", digits: int = 4) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.{digits}f}{unit}"
    return f"{v}{unit}"


def _fmt_ci(v, ci, digits: int = 4) -> str:
    """A value with its 95 % interval, compactly: ``0.0144 [0.0123–0.0174]``."""
    if v is None:
        return "–"
    if not ci:
        return _fmt(v, digits=digits)
    return f"{_fmt(v, digits=digits)} [{ci[0]:.{digits}f}–{ci[1]:.{digits}f}]"


def _load(out: Path, name: str) -> dict:
    p = out / name / "summary.json"
    return json.loads(p.read_text()) if p.exists() else {"controllers": {}}


def _terrains(summary: dict) -> list[str | None]:
    """Terrains with their own rows in SUMMARY.md: the headline (flat), then any other (rough)."""
    seen = {t for c in summary["controllers"].values() for t in (c.get("by_terrain") or {})}
    return [None, *sorted(t for t in seen if t != summary.get("headline_terrain", "flat"))] if len(seen) > 1 else [None]


def _robot_sentence(robot: str) -> str:
    """Which robot the tables are for, and how the experiments were scaled to it."""
    spec = get_robot_spec(robot)
    ours = f"ours from MuJoCo on {spec.display_name} (example-robot-data)"
    if spec.length_scale == 1.0 and spec.mass_scale == 1.0:
        return ours + "."
    return (
        f"{ours}, with every experiment's lengths scaled by {spec.length_scale:g} and its masses and forces by "
        f"{spec.mass_scale:g} (experiments/README.md, Robots): compare with the paper through those scales."
    )


def summary_markdown(
    out: Path,
    quick: bool,
    wall_s: float | None,
    timings: dict,
    skipped: dict | None = None,
    robot: str = DEFAULT_ROBOT,
    other: str | None = None,
) -> str:
    """``other``: the second profile; each row of an experiment with an ``EXPERIMENT.OTHER`` table gets a
    twin row under it with that table's figure (ideal | other, side by side)."""
    s = {name: _load(out, name) for name in list_experiments()}
    s_other = {
        name: _load(out, f"{name}.{other}")
        for name in HEADLINE_BOTH_PROFILES
        if other and (out / f"{name}.{other}" / "summary.json").exists()
    }
    ctrls = sorted({c for v in s.values() for c in v["controllers"]} - {"stand"})
    rows = []
    header = ["metric", *ctrls, "paper"]

    def fig(exp: str, c: str, terrain: str | None, table: dict | None = None) -> dict:
        """One controller's figures: the headline (top level) or one terrain's block."""
        top = (table or s[exp])["controllers"].get(c, {})
        return top if terrain is None else (top.get("by_terrain") or {}).get(terrain, {})

    def row(label, exp, cell, paper, other_only=False):  # noqa: E306
        """One row per terrain of ``exp``: flat (the headline) first, a rough row under it; with a table under
        the second profile, each row's twin under it. ``other_only``: the twins alone (a figure only the
        second profile has)."""
        for t in _terrains(s[exp]):
            name = label if len(_terrains(s[exp])) == 1 else f"{label}, {t or s[exp].get('headline_terrain', 'flat')}"
            if not other_only:
                rows.append([name, *[cell(fig(exp, c, t)) for c in ctrls], paper if t is None else "–"])
            if exp in s_other:
                rows.append([f"{name} · {other}", *[cell(fig(exp, c, t, s_other[exp])) for c in ctrls], "–"])

    def err(k):
        return lambda f: _fmt_ci(f.get(k), f.get(f"{k}_ci95"))

    def rate(k):
        return lambda f: _fmt_ci(f.get(k), f.get(f"{k}_ci95"), digits=2)

    def num(k, digits=2):
        return lambda f: _fmt(f.get(k), digits=digits)

    row("close-range mean error [m]", "close_range_tracking", err("mean_error_m"), "0.037 (learned), 0.041 (IK)")
    row(
        "close-range median / p90 [m]",
        "close_range_tracking",
        lambda f: f"{_fmt(f.get('median_error_m'))} / {_fmt(f.get('p90_error_m'))}",
        "–",
    )
    row(
        "close-range mean error, IK-reachable targets [m]",
        "close_range_tracking",
        err("reachable_mean_error_m"),
        "0.041 (IK)",
    )
    row("close-range IK-reachable fraction", "close_range_tracking", num("reachable_fraction"), "–")
    row("close-range fall rate", "close_range_tracking", rate("fall_rate"), "–")
    row("far-range mean error [m]", "far_range_tracking", err("mean_error_m"), "0.043 (learned)")
    row("far-range fall rate", "far_range_tracking", rate("fall_rate"), "–")
    row("far-range mean error on μ = 0.3, friction not told [m]", "far_range_low_friction", err("mean_error_m"), "–")
    row("far-range fall rate on μ = 0.3", "far_range_low_friction", rate("fall_rate"), "–")
    row(
        "far-range base travel [m] / walking time [s], episodes that stood",
        "far_range_tracking",
        lambda f: f"{_fmt(f.get('base_travel_m_mean'), digits=2)} / {_fmt(f.get('walking_s_mean'), digits=1)}",
        "–",
    )

    def swing_air(f):
        n, k = f.get("n_walked_episodes"), f.get("n_four_legged_episodes")
        return _fmt(f.get("swing_air_while_walking"), digits=2) + (f" ({k} of {n} on four legs)" if n else "")

    row(
        "far-range swing foot in the air while walking (three-legged gait: 1.00)",
        "far_range_tracking",
        swing_air,
        "1.00 (three legs)",
    )
    row("far-range stance kept rate", "far_range_tracking", rate("stance_kept_rate"), "–")

    row(
        "far-range estimator height error, largest / median of each episode's largest [m]",
        "far_range_tracking",
        lambda f: (
            f"{_fmt(f.get('estimator_height_error_max_m_max'))} / {_fmt(f.get('estimator_height_error_max_m_median'))}"
        ),
        "–",
        other_only=True,  # only the estimating profile has an estimator
    )

    def air_share(f):  # loco experiments: pooled share of walking time with the swing foot up (docs/metrics.md)
        n, k = f.get("n_walked_episodes"), f.get("n_four_legged_episodes")
        v = _fmt_ci(f.get("swing_air_share"), f.get("swing_air_share_ci95"), digits=2)
        return v + (f" ({k} of {n} on four legs)" if n else "")

    for exp, label in (("teleop_tracking", "teleop"), ("carry", "carry 2 kg")):
        row(f"{label}: tracking error while the target moves [m]", exp, err("moving_error_mean_m_mean"), "–")
        row(
            f"{label}: RMS error while moving [m] / lag [s]",
            exp,
            lambda f: (
                f"{_fmt_ci(f.get('moving_error_rms_m_mean'), f.get('moving_error_rms_m_mean_ci95'), digits=3)} / "
                f"{_fmt_ci(f.get('lag_s_mean'), f.get('lag_s_mean_ci95'), digits=2)}"
            ),
            "–",
        )
        row(f"{label}: final error after the last hold [m]", exp, err("mean_error_m"), "–")
        row(f"{label}: swing foot in the air while walking (three legs: 1.00)", exp, air_share, "1.00 (three legs)")
        row(
            f"{label}: swing-foot ground contact [s] / distance walked [m] / steps",
            exp,
            lambda f: (
                f"{_fmt(f.get('swing_ground_contact_s_mean'), digits=2)} / "
                f"{_fmt(f.get('distance_walked_m_mean'), digits=2)} / {_fmt(f.get('n_steps_mean'), digits=1)}"
            ),
            "–",
        )
        ok = f"{label}: success (foot never down after the lift, final ≤ 0.05 m, no fall)"
        row(ok, exp, rate("success_rate"), "–")
        row(f"{label}: fall rate", exp, rate("fall_rate"), "–")

    def reached(f):
        n, k, ci = f.get("n_samples"), f.get("n_reached"), f.get("reached_fraction_ci95")
        if not n:
            return "–/–"
        walked = f" ({f['n_reached_stepping']} by stepping)" if f.get("n_reached_stepping") else ""
        return f"{k}/{n}" + (f" [{100 * ci[0]:.0f}–{100 * ci[1]:.0f} %]" if ci else "") + walked

    row("workspace reached / samples [95 % interval of the fraction]", "close_range_workspace", reached, "Fig. 6")
    row("workspace volume [m³]", "close_range_workspace", err("volume_m3"), "–")
    for d in ("+x", "-x", "+y", "-y"):
        row(
            f"base push survived {d} [N]",
            "base_disturbance",
            lambda f, d=d: _fmt((f.get("max_force_survived_n") or {}).get(d), digits=0),
            "≥ 132",
        )
    ref_n = push_reference_n({"robot": robot})  # the force the summary's "at 132 N" figures are taken at
    scale = get_robot_spec(robot).mass_scale
    at_ref = f"{PUSH_REFERENCE_N:.0f} N" if scale == 1.0 else f"{PUSH_REFERENCE_N:.0f} N x {scale:g} = {ref_n:.0f} N"
    row(
        f"base displacement at {at_ref} +x [m]",
        "base_disturbance",
        lambda f: _fmt((f.get("displacement_m_at_132n") or {}).get("+x")),
        "≤ 0.1",
    )
    row(
        f"error increase at {at_ref} +x [m]",
        "base_disturbance",
        lambda f: _fmt((f.get("error_increase_m_at_132n") or {}).get("+x")),
        "0.06",
    )
    row("slippery (μ 0.1): standing rate", "slippery", rate("standing_rate"), "stays up")
    row("slippery: max stance-foot slip [m]", "slippery", lambda f: _fmt(f.get("stance_foot_slip_m_max")), "slips")

    def payload_cell(f):
        return f"{_fmt_ci(f.get('mean_error_m'), f.get('mean_error_m_ci95'))} / {_fmt(f.get('fall_rate'), digits=2)}"

    row("payload: mean error [m] / fall rate, all masses", "payload", payload_cell, "–")
    paper_kg = PAPER_PAYLOAD_KG * scale  # the paper's backpack, scaled to the robot like the sweep's masses
    row(
        f"payload {_fmt(paper_kg, digits=2 if scale != 1.0 else 0)} kg: mean error [m] / fall rate",
        "payload",
        lambda f: payload_cell(payload_figures(f, paper_kg)),
        "2 kg carried",
    )

    def settling(e):
        def cell(f):
            by_ep = (f.get("by_episode") or {}).get(e) or {}
            if by_ep.get("n_episodes", 1) > 1:  # several terrain seeds: median, and how many settled
                med = by_ep.get("settling_time_s_median")
                return f"{_fmt(med, digits=2)} ({by_ep['n_settled']}/{by_ep['n_episodes']} settled)"
            return _fmt(((f.get("by_target") or {}).get(e) or {}).get("settling_time_s"), digits=2)

        return cell

    for e, label in (("0", "close"), ("1", "far")):
        row(f"step response {label}: settling time to 0.05 m [s]", "step_response", settling(e), "–")
    row(
        "compute per call, median [µs]",
        "close_range_tracking",
        lambda f: _fmt(f.get("compute_us_median"), digits=0),
        "–",
    )

    st_top = s["stand_still"]["controllers"].get("stand", {})
    st_by = st_top.get("by_terrain") or {"flat + rough": st_top}

    def stand_line(t, st):
        return (
            f"{t}: max base height change {_fmt(st.get('base_height_change_m_max'), ' m', 4)}, "
            f"max stance-foot slip {_fmt(st.get('stance_foot_slip_m_max'), ' m', 4)}, "
            f"fall rate {_fmt(st.get('fall_rate'), digits=2)}"
        )

    lines = [
        "# pedibench results",
        "",
        f"Generated by `pedibench reproduce {'--quick' if quick else '--full'}`; "
        + (
            f"this pass took {wall_s:.0f} s (rows already in the tables are kept, not rerun: "
            if wall_s is not None
            else "rebuilt from the tables without simulating (`pedibench reproduce --summary-only`: "
        )
        + "each table's provenance.json lists every run that added rows). "
        f"{'Quick run: small sample counts, numbers are indicative only. ' if quick else ''}"
        "Every number comes from the results files next to this one; the paper's numbers are from Isaac Gym "
        "on ANYmal D, " + _robot_sentence(robot),
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
        *["| " + " | ".join(r) + " |" for r in rows],
        "",
        *(
            [
                f"Rows marked `· {other}`: the row above under the `{other}` profile (estimated state, sensor noise, "
                f"latency, drive limits; docs/realism.md), same episodes, tables `EXPERIMENT.{other}/`; paired "
                f"verdicts: `pedibench compare {out}/EXPERIMENT {out}/EXPERIMENT.{other} -c CONTROLLER`.",
                "",
            ]
            if s_other
            else []
        ),
        "Brackets: 95 % intervals (errors: seeded BCa bootstrap over episodes; rates and counts: Wilson). "
        "They describe one sample of targets; for A-against-B verdicts on the same episodes run "
        "`pedibench compare` (docs/statistics.md).",
        "",
        "stand_still (stand controller, 10 s): " + "; ".join(stand_line(t, v) for t, v in st_by.items()) + ".",
        "",
        "Failed episodes (exceptions) per experiment: "
        + ", ".join(f"{k}: {sum(v.get('n_failed_episodes', 0) for v in s[k]['controllers'].values())}" for k in s),
        "",
        *diverged_lines(s),
        *estimate_lost_lines(
            {f"{k}.{other}": v for k, v in s_other.items()}
            | ({f"{SIM_TO_REAL}.{other}": _load(out, f"{SIM_TO_REAL}.{other}")} if other else {})
        ),
        *(f"Controller `{c}` was not run: {why}" for c, why in (skipped or {}).items()),
        "",
        ("Run time per experiment [s]: " + ", ".join(f"{k} {v:.0f}" for k, v in timings.items())) if timings else "",
        "",
        figures_markdown(out),  # overview and each figure, captions naming the paper's figures (figures/registry.py)
        "",
    ]
    return "\n".join(lines)
