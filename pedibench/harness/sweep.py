"""Run an experiment for several controllers across processes, resumably.

Rows are appended to ``OUT/EXPERIMENT/results.jsonl`` as episodes finish;
a rerun skips the keys already there, so a killed sweep resumes without
losing or duplicating rows. An episode that raises is stored as a failed
row (with the error text) and counted in the summary, never dropped.
"""

from __future__ import annotations

import importlib.metadata
import json
import platform
import time
import traceback
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from pedibench.control.protocol import controller_fingerprint, make_controller
from pedibench.core.errors import OptionRangeError, PedibenchError, check_seed, read_json
from pedibench.fidelity.profile import IDEAL, Profile, load_profile
from pedibench.harness import timing
from pedibench.harness.episode import RECORD_DT_S, EpisodeSpec, episode_metrics, episode_trace, run_episode
from pedibench.harness.executors import Executor, LocalExecutor
from pedibench.harness.experiment import MAX_EPISODES_PER_RUN, Experiment, Scenario, check_episode_budget
from pedibench.harness.lock import ResultsLock
from pedibench.harness.results import ResultsTable, RowKey, atomic_write_json, dumps, provenance
from pedibench.harness.scenes import row_series as scene_row_series
from pedibench.harness.scenes import score as scene_score
from pedibench.robots.model import load_robot
from pedibench.sim.world import Simulator, steps_per_period

SERIES_DT_S = 0.04  # down-sampling of stored time series
# The most samples one stored series has: a longer episode is sampled more coarsely (its step chosen from its
# length), so that a row stays a few kB (a 30 s moving-target episode at 0.04 s was 28 kB a row). Episodes up
# to 10 s (step response, base pushes: the series the settling times are read from) keep the 0.04 s.
MAX_SERIES_SAMPLES = 256
_CONTROLLERS: dict[str, object] = {}


_ANY = object()


def _controller(name: str, robot_name: str, fingerprint=_ANY):
    """The controller built once per process; ``fingerprint``: the one the run's driver recorded.

    A worker that outlives a run (Ray) rebuilds a cached controller whose fingerprint is not the
    run's; one that still differs (another policy file at the same path on this machine) raises.
    """
    key = f"{robot_name}/{name}"
    stale = fingerprint is not _ANY and key in _CONTROLLERS and controller_fingerprint(_CONTROLLERS[key]) != fingerprint
    if key not in _CONTROLLERS or stale:
        _CONTROLLERS[key] = make_controller(name, load_robot(robot_name))
        got = controller_fingerprint(_CONTROLLERS[key])
        if fingerprint is not _ANY and got != fingerprint:
            raise PedibenchError(
                f"controller {name} on {platform.node()} has fingerprint {got}, the run's is {fingerprint}: "
                "every machine needs the same policy files"
            )
    return _CONTROLLERS[key]


def _run_one(job) -> tuple[RowKey, dict]:
    key, ctrl_name, spec, target, params, record_series, *fingerprint = job
    clock = timing.EpisodeClock() if timing.enabled() else None  # reproduce --timing (harness.timing)
    try:
        sim = Simulator(spec.world, spec.disturbances)
        ctrl = _controller(ctrl_name, spec.world.robot, *fingerprint[:1])
        if clock is not None:
            ctrl = clock.instrument(sim, ctrl)
        samples: list[tuple[float, dict]] = []  # scene episodes: (time s, object read-out) at every control call
        on_control = None
        if sim.scene is not None:
            scene_rt = sim.scene

            def on_control(state, _target, _rt=scene_rt, _data=sim.data):
                samples.append((state.time_s, _rt.read(_data)))

        rec = run_episode(sim, ctrl, spec, on_control=on_control)
        if clock is not None:
            clock.episode_done()
        if rec.divergence is not None:  # not data: no metrics, the time and reason instead (harness.divergence)
            return key, timing.attach(diverged_values(rec, target, params), clock)
        stance = tuple(i for i in range(len(sim.robot.spec.legs)) if i != sim.robot.spec.swing_index)
        values = {"metrics": episode_metrics(rec, spec, stance), "target": target, "params": params, "error": None}
        # Base path and footholds (pedibench.harness.episode.episode_trace); a moving target is stored once, in
        # the series where the figures read it if the series has it (below), else in the trace.
        series_target = record_series and spec.path is not None and rec.control is not None
        values["trace"] = episode_trace(rec, with_target=not series_target)
        if sim.scene is not None and spec.world.scene is not None:
            # success, time_to_success_s, peak_force_n (the per-physics-step peak), object pose
            t_s = [t for t, _ in samples]
            values["metrics"].update(
                scene_score(
                    spec.world.scene,
                    t_s,
                    [r for _, r in samples],
                    rec.fallen,
                    sim.scene.peak_force_n,
                    swing_contact=(rec.t_s, rec.foot_contact[:, sim.robot.spec.swing_index]),
                )
            )
        if record_series:
            step = series_step(rec.t_s)
            # The base path is in the trace; the series keeps what is read over time: the error (and below the
            # moving target and the scene's objects).
            values["series"] = {
                "t_s": np.round(rec.t_s[::step], 4).tolist(),
                "error_m": np.round(rec.error_m[::step], 5).tolist(),
            }
            if spec.world.scene is not None:  # the objects at every control call, bounded the same way
                t_scene = np.array([t for t, _ in samples])
                dt_scene = series_step(t_scene) * float(np.diff(t_scene).mean()) if len(t_scene) > 1 else SERIES_DT_S
                values["series"]["scene"] = scene_row_series(spec.world.scene, samples, dt_scene)
            if series_target and rec.control is not None:  # the moving target, (n, 3) m control frame
                tgt = (rec.target_world[::step] - rec.control.origin_world) @ rec.control.rotation_control_to_world
                values["series"]["target_m"] = np.round(tgt, 4).tolist()
    except Exception as exc:  # noqa: BLE001 - a failing episode is a result, not a crash
        values = {
            "metrics": None,
            "target": target,
            "params": params,
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(limit=5),
        }
    return key, timing.attach(values, clock)


def series_step(t_s: np.ndarray, dt_s: float = SERIES_DT_S, max_samples: int = MAX_SERIES_SAMPLES) -> int:
    """The record-sample step of a stored series: every ``dt_s``, or coarser where that would give more than
    ``max_samples`` samples (``t_s[::step]`` has at most ``max_samples``)."""
    n = len(t_s)
    if n < 2:
        return 1
    step = max(1, int(round(dt_s / max(float(np.diff(t_s).mean()), 1e-9))))
    return max(step, -(-n // max_samples))  # ceil(n / max_samples)


def diverged_values(rec, target, params) -> dict:
    """The row of an episode that diverged: ``status`` "diverged", ``divergence`` {time_s, reason, detail},
    no metrics. ``error`` holds the same in words, so that a reader that knows only failed rows
    (``error`` set, ``metrics`` None) never takes it for data."""
    div = rec.divergence
    return {
        "status": "diverged",
        "divergence": {**div.as_dict(), "n_calls": int(rec.n_calls)},
        "metrics": None,
        "target": target,
        "params": params,
        "error": f"Diverged: {div}",
    }


def jobs_for(
    exp: Experiment,
    controllers: list[str],
    seed: int | Sequence[int],
    profile: Profile | None = None,
    fingerprints: dict | None = None,
):
    """Episode jobs, seed-major; with ``fingerprints`` each job carries its controller's, checked where it runs."""
    robot = load_robot(exp.robot)
    for sd in seed_list(seed):
        eps = exp.episodes(robot, sd)
        for ctrl in controllers:
            for sc, i, spec, target in eps:
                if profile is not None and not profile.is_ideal:
                    spec = replace(spec, profile=profile)
                key = RowKey(exp.name, ctrl, sc.name, i, sd)
                tgt = None if not np.all(np.isfinite(target)) else [float(x) for x in target]
                fp = () if fingerprints is None else (fingerprints.get(ctrl),)
                yield (key, ctrl, spec, tgt, dict(sc.params), exp.record_series, *fp)


def seed_list(seed: int | Sequence[int]) -> tuple[int, ...]:
    """One sampling seed or several, as a tuple (order kept)."""
    if isinstance(seed, Sequence):
        return tuple(seed)
    return (seed,)


MAX_SEEDS = 1000  # a typo such as 0-99999999 is refused, not expanded into a run that never ends


def parse_seeds(text: str) -> tuple[int, ...]:
    """``--seeds`` text: ``0,1,2`` or ``0-4`` or a mix (``0,3-5``) -> (0, 1, 2) etc., each seed once."""
    out: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        lo, sep, hi = part.partition("-")
        try:
            vals = range(int(lo), int(hi) + 1) if sep else range(int(part), int(part) + 1)
        except ValueError:
            raise PedibenchError(f"--seeds {text!r}: {part!r} is not a seed or a range A-B of seeds") from None
        if not vals:
            raise PedibenchError(f"--seeds {text!r}: range {part!r} is empty")
        if len(out) + len(vals) > MAX_SEEDS:
            raise PedibenchError(f"--seeds {text!r}: more than {MAX_SEEDS} seeds")
        twice = set(out).intersection(vals)
        if twice:
            raise PedibenchError(f"--seeds {text!r}: seed {min(twice)} is given twice")
        out.extend(vals)
    return tuple(out)


def _definition(raw: dict | None, quick: bool) -> dict | None:
    """The part of an experiment file a run in this mode depends on: the prose ``description`` never, and a
    full run not the ``[quick]`` overrides, so rewording a file or re-sizing its quick pass leaves the tables
    resumable."""
    if not isinstance(raw, dict):
        return raw
    unused = {"description"} if quick else {"description", "quick"}
    return {k: v for k, v in raw.items() if k not in unused}


def table_seeds(config: dict) -> tuple[int, ...]:
    """The sampling seeds a table's provenance config lists (tables before multi-seed runs: ``seed``)."""
    if "seeds" in config:
        return tuple(config["seeds"])
    return (config["seed"],) if config.get("seed") is not None else ()


def run_experiment(
    exp: Experiment,
    controllers: list[str],
    out_dir: str | Path,
    seed: int | Sequence[int] = 0,
    workers: int | None = None,
    progress: bool = True,
    quick: bool = False,
    rerun: tuple[str, ...] = (),
    executor: Executor | None = None,
    profile: Profile | None = None,
    run_name: str | None = None,
    max_episodes: int = MAX_EPISODES_PER_RUN,
) -> Path:
    """Run (or resume) ``exp`` for ``controllers``; returns the experiment's run directory.

    The run directory is written by one process at a time: this one holds its lock
    (``pedibench.harness.lock``) from before the table is opened until the last row is appended; a
    second writer is refused (``ResultsLockedError``). ``max_episodes``: the most episodes (targets x
    scenarios x seeds x controllers) this run may have (``--max-episodes``), checked before anything is
    built. The other arguments are ``_run_experiment``'s.
    """
    seeds = seed_list(seed)
    check_run_settings(out_dir, seeds, workers)
    check_episode_budget(exp, len(seeds), len(controllers), max_episodes)
    with ResultsLock(Path(out_dir) / (run_name or exp.name)):
        return _run_experiment(
            exp, controllers, out_dir, seed, workers, progress, quick, rerun, executor, profile, run_name
        )


def _run_experiment(
    exp: Experiment,
    controllers: list[str],
    out_dir: str | Path,
    seed: int | Sequence[int] = 0,
    workers: int | None = None,
    progress: bool = True,
    quick: bool = False,
    rerun: tuple[str, ...] = (),
    executor: Executor | None = None,
    profile: Profile | None = None,
    run_name: str | None = None,
) -> Path:
    """Run (or resume) ``exp`` for ``controllers``; returns the experiment's run directory.

    ``rerun``: controllers whose existing rows are dropped first (e.g. after retraining a policy).
    ``executor``: where the episodes run (``pedibench.harness.executors``; default: the local pool of
    ``workers`` processes). Whichever it is, only this process writes rows, as they arrive.
    ``profile``: what the controllers see and drive (``pedibench.fidelity.profile``; default ``ideal``).
    ``run_name``: the run directory's name under ``out_dir`` (default: the experiment's name).
    ``seed``: one sampling seed or several (``run --seeds 0,1,2``): every seed's episodes go into the
    one table, keyed by seed; a rerun may add seeds to a table, its provenance lists them all.
    """
    profile = load_profile(profile)
    seeds = seed_list(seed)
    check_run_settings(out_dir, seeds, workers)
    executor_name = executor.name if executor is not None else "local"
    robot = load_robot(exp.robot)
    _CONTROLLERS.clear()  # built afresh per run: a policy file may have changed since the last one
    # Fail fast, before any file is written: unknown names and timings that don't divide.
    steps_per_period(exp.physics_dt_s, RECORD_DT_S)
    for c in controllers:
        t_build = time.perf_counter()
        period = _controller(c, exp.robot).control_dt_s
        if timing.enabled():  # built here once per run; forked workers inherit it
            timing.PROFILE.add(run_name or exp.name, c, "model_build", time.perf_counter() - t_build)
        if period is not None:
            steps_per_period(exp.physics_dt_s, period)
    run_dir = Path(out_dir) / (run_name or exp.name)
    table = ResultsTable(run_dir / "results.jsonl")
    prov_path = run_dir / "provenance.json"
    old = read_json(prov_path) if prov_path.exists() else {}
    if old and old["config"].get("quick") != quick:
        # Quick and full runs share row keys but not episode specs: never mix them in one table.
        raise PedibenchError(
            f"{run_dir} holds a run with quick={old['config'].get('quick')}; this one has quick={quick}: "
            "choose another --out"
        )
    # Seeds only add rows under their own keys, so a table may gain seeds; it lists them all.
    all_seeds = tuple(dict.fromkeys([*table_seeds(old.get("config", {})), *seeds]))
    old_profile = (old.get("config", {}).get("profile") or IDEAL.provenance()) if old else None
    if old_profile is not None and old_profile["digest"] != profile.digest():
        # Same keys, other sensing/estimation/actuation: one table never mixes profiles.
        raise PedibenchError(
            f"{run_dir} holds a run under profile {old_profile['name']!r} ({old_profile['digest']}); this one is "
            f"{profile.name!r} ({profile.digest()}): choose another --out"
        )
    if old and _definition(old["config"].get("experiment"), quick) != _definition(json.loads(dumps(exp.raw)), quick):
        # Same keys, edited definition: resuming would pass old rows off as the new experiment.
        raise PedibenchError(f"{run_dir} was made from a different definition of {exp.name}: choose another --out")
    # A controller that declares a fingerprint (e.g. its policy file's hash) must not resume rows
    # made by another one of the same name: they would be reported as this controller's.
    # Checked before ``rerun`` drops anything, so a refused run changes nothing.
    fingerprints = {k: v for k, v in old.get("controller_fingerprints", {}).items() if k not in rerun}
    have_rows = {r["key"]["controller"] for r in table.rows()} - set(rerun)
    for c in controllers:
        fp = controller_fingerprint(_controller(c, exp.robot))
        if c in have_rows and fingerprints.get(c) != fp:
            raise PedibenchError(
                f"{run_dir} holds rows of {c} made with fingerprint {fingerprints.get(c)}, this {c} is {fp} "
                f"(another policy file?): rerun it with --rerun {c}, or choose another --out"
            )
        fingerprints[c] = fp
    if rerun:
        table.drop_controllers(set(rerun))
    history = old.get("history", [])
    prov = provenance(
        {
            "experiment": exp.raw,
            "path": exp.path,
            # the table's controllers: this run's after those of the runs before it (a resumed or partial rerun;
            # one whose rows --rerun drops without running it again is gone)
            "controllers": list(
                dict.fromkeys(
                    [*(c for c in old.get("config", {}).get("controllers", []) if c not in rerun), *controllers]
                )
            ),
            "seeds": list(all_seeds),
            "quick": quick,
            "profile": profile.provenance(),
            "footprint_control": _footprint_control(robot),
            "resolved": {
                "duration_s": exp.duration_s,
                "n_scenarios": len(exp.scenarios),
                "n_targets": len(exp.target_points(robot, seeds[0])),
                "physics_dt_s": exp.physics_dt_s,
            },
        }
    )
    prov["controller_fingerprints"] = fingerprints
    # Every run that added rows to this table leaves its commit, time and command line here.
    prov["history"] = [
        *history,
        {**{k: prov[k] for k in ("git_commit", "git_dirty", "time_utc", "argv")}, "executor": executor_name},
    ]
    atomic_write_json(prov_path, prov)
    todo = [j for j in jobs_for(exp, controllers, seeds, profile, fingerprints) if not table.has(j[0])]
    executor = executor or LocalExecutor(workers)
    bar = tqdm(total=len(todo), desc=exp.name, disable=not progress, unit="ep")
    oracles_written = False
    try:
        for key, values in executor.map_unordered(_run_one, todo):
            phases = values.pop("timing", None)  # reproduce --timing: the profile's, not the row's
            if phases is not None:
                timing.PROFILE.add_episode(run_dir.name, key.controller, phases)
            table.append(key, values)
            bar.update()
            if not oracles_written:
                # The workers hold the other episodes by now: the oracles (no simulation) are computed beside
                # them rather than after the last one, so a pool's run has no serial tail for them.
                write_oracles(exp, robot, run_dir, all_seeds)
                oracles_written = True
    finally:
        bar.close()
    if not oracles_written:
        write_oracles(exp, robot, run_dir, all_seeds)
    return run_dir


def check_run_settings(out_dir: str | Path, seed: int | Sequence[int], workers: int | None) -> None:
    """Refuse, before anything is written, an output path that is a file and out-of-range numbers."""
    p = Path(out_dir)
    for q in (p, *p.parents):
        if q.exists() and not q.is_dir():
            raise PedibenchError(f"--out {out_dir}: {q} is a file, not a folder")
    seeds = seed_list(seed)
    if not seeds:
        raise PedibenchError("--seeds: no seed given")
    if len(set(seeds)) != len(seeds):
        raise PedibenchError(f"--seeds {list(seeds)}: a seed is given twice")
    for sd in seeds:
        check_seed(sd)
    if workers is not None and (not isinstance(workers, int) or isinstance(workers, bool) or not 1 <= workers <= 1024):
        raise OptionRangeError("--workers", workers, "an integer in [1, 1024]")


def _footprint_control(robot) -> list:
    """Nominal feet (4, 3) m in the control frame, for the workspace figures."""
    q = robot.nominal_pin_q()
    return (robot.foot_positions(q) - q[:3]).tolist()


def write_oracles(exp: Experiment, robot, run_dir: Path, seed: int | Sequence[int]) -> None:
    """Kinematic/static reachability layers (no simulation) for the experiment's targets.

    The top level holds the first seed's targets and layers (indexed by episode); with several
    seeds, ``by_seed`` holds each seed's, so a (seed, episode) row finds its own target's layer.
    """
    if not exp.raw.get("oracles", False) or exp.targets.sampler == "none":
        return
    fns, errors = {}, {}
    for ep in importlib.metadata.entry_points(group="pedibench.workspaces"):
        try:
            fns[ep.name] = ep.load()
        except Exception as exc:  # noqa: BLE001 - an unavailable oracle is reported, not fatal
            errors[ep.name] = f"{type(exc).__name__}: {exc}"
    by_seed = {}
    for sd in seed_list(seed):
        pts = exp.target_points(robot, sd)
        layers = {}
        for name, fn in fns.items():
            try:
                layers[name] = [bool(x) for x in fn(robot, pts)]
            except Exception as exc:  # noqa: BLE001
                errors[name] = f"{type(exc).__name__}: {exc}"
        by_seed[str(sd)] = {"targets": pts.tolist(), "layers": {k: v for k, v in layers.items() if k not in errors}}
    first = next(iter(by_seed.values()))
    out = {"targets": first["targets"], "layers": first["layers"], "errors": errors}
    if len(by_seed) > 1:
        out["by_seed"] = by_seed
    atomic_write_json(run_dir / "oracles.json", out)


__all__ = ["run_experiment", "jobs_for", "Scenario", "EpisodeSpec"]
