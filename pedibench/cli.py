"""The ``pedibench`` command. Every sub-command's ``--help`` documents it.

Bad input ends in a one-line ``pedibench: error: ...`` and exit code 2;
nothing is written before the inputs have been validated.
"""

from __future__ import annotations

import argparse
import errno
import importlib.metadata
import json
import os
import sys
import time
from pathlib import Path

# One BLAS thread, set before numpy loads (a value already exported wins): every matrix here is small (QPs of
# ~100 variables), and OpenBLAS threads only contend with each other and with the sweep's worker processes;
# on a busy 2-core machine they made an MPC solve 36 ms instead of 0.7 ms (docs/performance.md).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pedibench.core.errors import PedibenchError  # noqa: E402

DEFAULT_OUT = "results"
# OSErrors a user causes and fixes: a full disk or quota, a read-only or foreign folder
_USER_OS_ERRORS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM}


def _cmd_list(args) -> int:
    from pedibench.control.protocol import registry
    from pedibench.harness.experiment import list_experiments, load_experiment
    from pedibench.robots.spec import ROBOTS

    print("robots:")
    for name in ROBOTS:
        print(f"  {name}")
    print("controllers:")
    for name, e in sorted(registry().items()):
        status = "" if e.factory else f"  (unavailable: {e.error})"
        print(f"  {name}{status}")
    print("experiments:")
    for name in list_experiments():
        print(f"  {name:24s} {load_experiment(name).kind}")
    from pedibench.fidelity.profile import list_profiles, load_profile

    print("profiles (--profile NAME or a .toml path; docs/realism.md):")
    for name in list_profiles():
        print(f"  {name:24s} {load_profile(name).description}")
    return 0


PROFILE_HELP = (
    "fidelity profile: ideal (default: exact state, ideal PD joints), realistic (estimated state, noisy "
    "sensors, latency, actuator limits), or the path of a profile .toml; see docs/realism.md"
)
ROBOT_HELP = (
    "robot name from `pedibench list` (default: the experiment's, anymal_c); lengths and masses of the "
    "experiment are scaled to it (experiments/README.md)"
)
MAX_EPISODES = 50_000  # pedibench.harness.experiment.MAX_EPISODES_PER_RUN (a test keeps them equal)
MAX_EPISODES_HELP = (
    f"the most episodes (targets x scenarios x seeds x controllers) one run may have (default {MAX_EPISODES}); a "
    "larger one is refused before anything is written (docs/errors.md)"
)
RERUN_HELP = "drop this controller's existing rows first and run it again (repeatable), e.g. after retraining"


def _add_executor_args(s: argparse.ArgumentParser) -> None:
    s.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="where episodes run: local processes (default), or Ray tasks on a cluster (needs the [ray] extra; "
        "docs/cluster.md). Rows are written by this process either way, so a killed run resumes the same",
    )
    s.add_argument(
        "--address",
        default=None,
        help="with --executor ray: the cluster to join, 'auto' or HOST:PORT (default: start a local Ray "
        "with --workers CPUs for this run)",
    )


def _controllers_or_all(names: list[str] | None) -> list[str]:
    from pedibench.control.protocol import available_controllers

    return names or available_controllers()


def _cmd_run(args) -> int:
    from pedibench.fidelity.profile import load_profile
    from pedibench.harness.executors import make_executor
    from pedibench.harness.experiment import load_experiment
    from pedibench.harness.sweep import check_run_settings, parse_seeds, run_experiment
    from pedibench.report.summary import write_summary

    exp = load_experiment(args.experiment, quick=args.quick, robot=args.robot)
    profile = load_profile(args.profile)
    ctrls = args.controller or ["stand"]
    seeds = parse_seeds(args.seeds) if args.seeds is not None else args.seed
    check_run_settings(args.out, seeds, args.workers)
    t0 = time.time()
    executor = make_executor(args.executor, workers=args.workers, address=args.address)
    try:
        executor.start()  # a Ray address that does not answer fails here, before anything is written
        run_dir = run_experiment(
            exp,
            ctrls,
            args.out,
            seed=seeds,
            workers=args.workers,
            progress=not args.no_progress,
            quick=args.quick,
            rerun=tuple(args.rerun or ()),
            executor=executor,
            profile=profile,
            max_episodes=args.max_episodes,
        )
    finally:
        executor.close()
    summary = write_summary(run_dir)
    _print_summary(summary)
    print(f"wrote {run_dir}/ in {time.time() - t0:.1f} s")
    if args.plot:
        from pedibench.report.figures.registry import plot_run

        for p in plot_run(run_dir):
            print(f"wrote {p}")
    return 0


def _print_summary(summary: dict) -> None:
    cols: tuple[str, ...] = ("n_episodes", "mean_error_m", "median_error_m", "p90_error_m", "fall_rate")
    cols += ("stance_kept_rate",)
    if summary.get("kind") == "scene":  # task scenes: the task's own figures
        cols = ("n_episodes", "success_rate", "time_to_success_s", "peak_force_n", "fall_rate")
    print(f"{summary['experiment']}:")
    w = max(17, *(len(c) + 1 for c in cols))  # 17 for the common columns
    print("  " + f"{'controller':16s}" + "".join(f"{c:>{w}s}" for c in cols))
    for name, s in summary["controllers"].items():
        vals = "".join(f"{s[c]:{w}.4f}" if isinstance(s.get(c), float) else f"{str(s.get(c)):>{w}s}" for c in cols)
        print(f"  {name:16s}{vals}")
        if s.get("n_failed_episodes"):
            print(f"    {s['n_failed_episodes']} episodes raised: {s['errors']}")
        if s.get("n_diverged_episodes"):  # not data: the simulation or the controller's output diverged
            first = s["diverged"][0]
            print(
                f"    {s['n_diverged_episodes']} episodes diverged (left out of every figure), first: "
                f"{first['scenario']} #{first['episode']} seed {first['seed']}: {first['reason']} at "
                f"{first['time_s']:.4g} s: {first['detail']}"
            )
        spread = s.get("seed_spread")
        if spread:  # several sampling seeds pooled above: how much one seed's figure moves
            parts = [
                f"{k[: -len('_range')]} {lo:.4f}..{hi:.4f}"
                for k, v in spread.items()
                if k.endswith("_range") and v and None not in v
                for lo, hi in [v]
            ]
            print(f"    {spread['n_seeds']} seeds, per-seed range: " + ", ".join(parts))


def _cmd_plot(args) -> int:
    from pedibench.report.figures.registry import plot_tree
    from pedibench.report.summary import write_summary

    root = Path(args.dir)
    runs = [root] if (root / "results.jsonl").exists() else sorted(p.parent for p in root.glob("*/results.jsonl"))
    for run_dir in runs:  # summaries are computed from the rows alone: refresh them with the figures
        if (run_dir / "provenance.json").exists():
            write_summary(run_dir)
    paths = plot_tree(root)
    if not paths:
        raise PedibenchError(f"no results (summary.json/results.jsonl) found under {args.dir}")
    for p in paths:
        print(f"wrote {p}")
    return 0


def _cmd_compare(args) -> int:
    from pedibench.report.compare import compare, format_report

    report = compare(args.dir_a, args.dir_b, controllers=args.controller, experiments=args.experiment)
    print(json.dumps(report, indent=2, sort_keys=True) if args.json else format_report(report))
    return 0


def _cmd_export_model(args) -> int:
    from pedibench.robots.model import load_robot
    from pedibench.robots.spec import DEFAULT_ROBOT, get_robot_spec
    from pedibench.sim.world import TerrainConfig, WorldConfig, build_world_spec

    if args.robot and args.robot_name and args.robot != args.robot_name:
        raise PedibenchError(f"two robots given: {args.robot_name!r} and --robot {args.robot!r}")
    robot = args.robot or args.robot_name or DEFAULT_ROBOT
    get_robot_spec(robot)
    cfg = WorldConfig(robot=robot, terrain=TerrainConfig(kind=args.terrain))
    spec = build_world_spec(load_robot(robot), cfg)
    spec.compile()
    from pedibench.harness.results import atomic_write_text

    atomic_write_text(args.out, spec.to_xml())
    print(f"wrote {args.out} (open with: python -m mujoco.viewer --mjcf {args.out})")
    return 0


def _cmd_bench(args) -> int:
    from pedibench.harness.bench import format_table, run_bench

    figures = run_bench(quick=not args.full, only=args.only, robot=args.robot, timing_files=args.timing_file)
    print(json.dumps(figures, indent=2, sort_keys=True) if args.json else format_table(figures))
    return 0


def _update_doc_tables(out: Path) -> None:
    """Regenerate the marked tables (``pedibench.report.doc_tables``) of the README.md and docs/*.md that sit
    beside the results folder ``out``; a folder elsewhere has none, and nothing is written."""
    from pedibench.report.doc_tables import update_docs

    for p in update_docs(out.resolve().parent, out):
        print(f"wrote the tables in {p}")


def _cmd_reproduce(args) -> int:
    if args.videos:  # the GL backend must be chosen before anything imports mujoco
        from pedibench.media.video import select_gl_backend

        select_gl_backend()
    from pedibench.reproduce import rebuild_summary, reproduce

    if args.summary_only:
        # nothing runs, so options that choose what runs would be silently ignored: refuse them
        options = {
            "--full": args.full,
            "-c": args.controller,
            "-e": args.experiment,
            "--rerun": args.rerun,
            "--videos": args.videos,
            "--robot": args.robot,
            "--profile": args.profile,
            "--seed": args.seed,
            "--workers": args.workers,
            "--max-episodes": args.max_episodes,
            "--executor": args.executor != "local",
            "--timing": args.timing,
        }
        given = [f for f, v in options.items() if v is not None and v is not False]
        if given:
            raise PedibenchError(f"--summary-only rebuilds from the tables in --out; it takes no {', '.join(given)}")
        print(f"wrote {rebuild_summary(Path(args.out))}")
        _update_doc_tables(Path(args.out))
        return 0
    reproduce(
        out=Path(args.out),
        quick=not args.full,
        controllers=args.controller,
        workers=args.workers,
        seed=0 if args.seed is None else args.seed,
        experiments=args.experiment,
        rerun=tuple(args.rerun or ()),
        max_episodes=MAX_EPISODES if args.max_episodes is None else args.max_episodes,
        videos=args.videos,
        executor=args.executor,
        address=args.address,
        profile=args.profile,
        robot=args.robot,
        timing=args.timing,
    )
    _update_doc_tables(Path(args.out))
    return 0


def _cmd_export(args) -> int:
    from pedibench.report.export import export

    path, n = export(args.dir, args.out, fmt=args.format)
    print(f"wrote {path} ({n} rows)")
    return 0


def _cmd_video(args) -> int:
    from pedibench.core.errors import check_seed
    from pedibench.media.video import VideoConfig, check_output_path, parse_target, select_gl_backend

    check_seed(args.seed)  # numpy would raise a bare ValueError deep in the target sampling
    cfg = VideoConfig(width=args.width, height=args.height, fps=args.fps, speed=args.speed)
    target = parse_target(args.target) if args.target is not None else None
    check_output_path(args.out)
    select_gl_backend()  # before anything imports mujoco
    from pedibench.media.video import make_video

    t0 = time.time()
    path, films = make_video(
        args.experiment,
        args.controller,
        args.out,
        episode=args.episode,
        target=target,
        scenario=args.scenario,
        seed=args.seed,
        cfg=cfg,
        quick=args.quick,
        progress=not args.no_progress,
    )
    for f in films:
        fell = f"fell at {f.record.fall_time_s:.2f} s" if f.record.fallen else "stood"
        print(f"  {f.controller:16s} final error {f.final_error_m:.4f} m, {fell}")
    n = len(films[0].frames)
    print(f"wrote {path} ({n} frames, {path.stat().st_size / 1e6:.2f} MB) in {time.time() - t0:.1f} s")
    return 0


def _cmd_viewer(args) -> int:
    from pedibench.media.viewer import run_viewer

    run_viewer(
        args.controller,
        robot=args.robot,
        scenario=args.scenario,
        push_n=args.push_n,
        foot_force_n=args.foot_force_n,
        max_wall_s=args.seconds,
    )
    return 0


def _cmd_train(args, rest: list[str]) -> int:
    eps = {e.name: e for e in importlib.metadata.entry_points(group="pedibench.train")}
    if "ppo" not in eps:
        raise PedibenchError("training is not installed: pip install -e '.[train]'")
    try:
        main = eps["ppo"].load()
    except ImportError as exc:
        raise PedibenchError(f"training needs the [train] extra (torch, rsl-rl-lib): {exc}") from None
    return int(main(rest) or 0)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pedibench",
        description="Benchmark pedipulation controllers (one foot tracks a target, three legs stand) in MuJoCo.",
        epilog="Results go to results/EXPERIMENT/ (results.jsonl, summary.json, provenance.json, figures).",
    )
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")

    s = sub.add_parser("list", help="list robots, controllers and experiments")
    s.set_defaults(fn=_cmd_list)

    s = sub.add_parser(
        "run",
        help="run one experiment for one or more controllers",
        description="Run (or resume) an experiment. Rows already in OUT/EXPERIMENT/results.jsonl "
        "are kept and skipped, so an interrupted run continues where it stopped.",
    )
    s.add_argument("experiment", help="a name from `pedibench list`, or the path of an experiment .toml file")
    s.add_argument("--controller", "-c", action="append", help="controller name (repeatable; default: stand)")
    s.add_argument("--quick", action="store_true", help="apply the experiment's [quick] overrides (small sizes)")
    s.add_argument("--out", default=DEFAULT_OUT, help=f"output directory (default: {DEFAULT_OUT})")
    seed = s.add_mutually_exclusive_group()
    seed.add_argument("--seed", type=int, default=0, help="seed for target sampling and disturbances (default 0)")
    seed.add_argument(
        "--seeds",
        metavar="LIST",
        help="several sampling seeds into one table, e.g. 0,1,2 or 0-4; summaries pool them and give the "
        "spread between seeds",
    )
    s.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    s.add_argument("--plot", action="store_true", help="also draw this experiment's figures")
    s.add_argument("--rerun", action="append", metavar="CONTROLLER", help=RERUN_HELP)
    s.add_argument("--profile", default="ideal", metavar="NAME|FILE", help=PROFILE_HELP)
    s.add_argument("--robot", default=None, help=ROBOT_HELP)
    s.add_argument("--max-episodes", type=int, default=MAX_EPISODES, metavar="N", help=MAX_EPISODES_HELP)
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_executor_args(s)
    s.set_defaults(fn=_cmd_run)

    s = sub.add_parser("plot", help="rebuild summary.json and redraw figures from results files alone (no simulation)")
    s.add_argument("dir", help="a results directory (one experiment, or a tree of them)")
    s.set_defaults(fn=_cmd_plot)

    s = sub.add_parser(
        "compare",
        help="paired comparison of two controllers on shared episodes: intervals, tests, a verdict",
        description="Pair the rows of controller A and B that share experiment, scenario, episode, seed and "
        "target, and report per experiment and terrain: the mean final-error difference with its 95 % "
        "bootstrap interval and the Wilcoxon signed-rank test, and exact McNemar tests for falls, stance "
        "kept and (workspace) targets reached, each with a verdict in words. Reads results files only. "
        "See docs/statistics.md.",
        epilog="examples: pedibench compare results -c placo_wbik -c wbc_qp   (one folder, first vs each other); "
        "pedibench compare results out/mine -c wbc_qp -c mine   (wbc_qp in results/ vs mine in out/mine/)",
    )
    s.add_argument("dir_a", metavar="DIR_A", help="a results folder (one experiment, or a tree such as results/)")
    s.add_argument("dir_b", metavar="DIR_B", nargs="?", help="a second folder (default: compare within DIR_A)")
    s.add_argument(
        "--controller",
        "-c",
        action="append",
        help="one folder: two or more controllers, the first compared with each of the others; two folders: "
        "-c NAME (the same name in both) or -c IN_A -c IN_B (default: every name in both)",
    )
    s.add_argument("--experiment", "-e", action="append", help="only these experiments (default: all shared)")
    s.add_argument("--json", action="store_true", help="print the same report as one JSON object")
    s.set_defaults(fn=_cmd_compare)

    s = sub.add_parser(
        "export",
        help="write results as one tidy table (one row per episode) for pandas, polars or a spreadsheet",
        description="Flatten every results.jsonl under DIR into one table: one row per episode with its key "
        "(experiment, controller, scenario, episode, seed), params.*, target_x_m/target_y_m/target_z_m, "
        "error, and every metric (nested ones as metric.sub). Reads results files only. csv and jsonl need "
        "nothing extra; parquet needs the [export] extra (pandas, pyarrow). See docs/export.md.",
        epilog="example: pedibench export results --format parquet --out results.parquet",
    )
    s.add_argument("dir", help="a results folder (one experiment, or a tree such as results/)")
    s.add_argument("--format", choices=("csv", "parquet", "jsonl"), default=None, help="default: from --out's suffix")
    s.add_argument("--out", required=True, help="output file, e.g. results.csv")
    s.set_defaults(fn=_cmd_export)

    s = sub.add_parser("export-model", help="write the generated MuJoCo model (MJCF) of a robot")
    s.add_argument("robot_name", nargs="?", metavar="ROBOT", help="robot name, e.g. anymal_c (or --robot)")
    s.add_argument("--robot", default=None, help="robot name (default: anymal_c)")
    s.add_argument("--out", required=True, help="output .xml path")
    s.add_argument("--terrain", choices=("flat", "rough"), default="flat")
    s.set_defaults(fn=_cmd_export_model)

    s = sub.add_parser("bench", help="measure speed figures (simulator, harness, controllers) in one run")
    s.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    s.add_argument("--full", action="store_true", help="longer measurements")
    s.add_argument("--only", action="append", help="only these groups (core, calls, or a bench entry-point name)")
    s.add_argument("--robot", default=None, help="robot for the figures (default: anymal_c)")
    s.add_argument(
        "--timing-file",
        action="append",
        metavar="TIMING_JSON",
        help="also list the wall time of a `reproduce --timing` run (its OUT/timing.json) beside its goal",
    )
    s.set_defaults(fn=_cmd_bench)

    s = sub.add_parser(
        "reproduce",
        help="run every experiment for every controller, then figures and SUMMARY.md",
        description="Quick by default (small sample counts, about 10 minutes on 2 cores). "
        "--full uses the paper's sizes.",
    )
    g = s.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", default=True, help="small sizes (default)")
    g.add_argument("--full", action="store_true", help="the paper's sample sizes")
    s.add_argument("--out", default=DEFAULT_OUT, help=f"output directory (default: {DEFAULT_OUT})")
    s.add_argument("--controller", "-c", action="append", help="restrict to these controllers (default: all)")
    s.add_argument("--experiment", "-e", action="append", help="restrict to these experiments (default: all)")
    s.add_argument("--rerun", action="append", metavar="CONTROLLER", help=RERUN_HELP)
    s.add_argument("--workers", type=int, default=None)
    s.add_argument("--max-episodes", type=int, default=None, metavar="N", help=MAX_EPISODES_HELP + ", per table")
    s.add_argument("--seed", type=int, default=None, help="seed for target sampling and disturbances (default 0)")
    s.add_argument(
        "--robot",
        default=None,
        help="robot for every experiment (default: anymal_c), each experiment scaled to it (experiments/README.md); "
        "controllers that cannot run it are skipped with the reason in SUMMARY.md",
    )
    s.add_argument(
        "--profile",
        default=None,
        metavar="NAME|FILE",
        help=PROFILE_HELP + "; sim_to_real always runs under ideal and under this profile (realistic if ideal)",
    )
    _add_executor_args(s)
    s.add_argument(
        "--videos",
        action="store_true",
        help="also film one chosen episode per experiment (all its controllers side by side) as OUT/EXPERIMENT/"
        "EXPERIMENT.gif (at most 2 MB each), linked from SUMMARY.md; needs EGL or OSMesa (docs/videos.md)",
    )
    s.add_argument(
        "--timing",
        action="store_true",
        help="also measure where the time goes (per experiment, controller and phase: model building, landing, "
        "stance plan, controller calls, physics, metrics, figures) into OUT/timing.md and OUT/timing.json "
        "(docs/performance.md)",
    )
    s.add_argument(
        "--summary-only",
        action="store_true",
        help="simulate nothing: rebuild every summary.json, figure, the overview and SUMMARY.md from the tables "
        "already in --out (their mode, robot and profile are read from provenance.json)",
    )
    s.set_defaults(fn=_cmd_reproduce)

    s = sub.add_parser(
        "video",
        help="film one episode (several controllers side by side) as a GIF or MP4",
        description="Re-run one episode of an experiment offscreen, through the same harness as `pedibench run` "
        "(so it shows what was measured), and write it as a GIF or MP4: target (magenta), the foot's trail "
        "(cyan), controller, time and current foot error. Needs an offscreen GL backend: EGL, or OSMesa "
        "(apt-get install libegl1 libgl1 libosmesa6); set MUJOCO_GL to force one. See docs/videos.md.",
        epilog="example: pedibench video close_range_tracking -c wbc_qp -c fixed_base_ik --episode 3 --out reach.gif",
    )
    s.add_argument("experiment", help="a name from `pedibench list`, or the path of an experiment .toml file")
    s.add_argument("--controller", "-c", action="append", required=True, help="controller (repeatable: tiles)")
    e = s.add_mutually_exclusive_group()
    e.add_argument("--episode", type=int, default=None, help="episode index within the scenario (default 0)")
    e.add_argument(
        "--target", metavar="X,Y,Z", help="a target of your own in m, in the experiment's target frame (control)"
    )
    s.add_argument("--scenario", help="scenario name (default: the experiment's first), e.g. push/+x/132N")
    s.add_argument("--seed", type=int, default=0, help="the run's seed (default 0): same targets as `run --seed`")
    s.add_argument("--quick", action="store_true", help="the experiment's [quick] settings")
    s.add_argument("--out", required=True, help="output file, .gif or .mp4")
    s.add_argument("--width", type=int, default=320, help="pixels per controller tile (default 320)")
    s.add_argument("--height", type=int, default=240, help="pixels (default 240)")
    s.add_argument("--fps", type=float, default=25.0, help="video frames per second (default 25)")
    s.add_argument("--speed", type=float, default=1.0, help="playback speed: simulated s per video s (default 1)")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.set_defaults(fn=_cmd_video)

    s = sub.add_parser(
        "viewer",
        help="interactive viewer: drag the foot target, the controller follows live",
        description="Open MuJoCo's viewer with the foot target as a mocap body (magenta sphere): double-click it, "
        "then Ctrl + right-drag to move it; the controller tracks it live. Keys: 7 toggles a base push, 8 a "
        "force on the swing foot, 9 resets (use 9, not Backspace). Needs a display. See docs/videos.md.",
    )
    s.add_argument("--controller", "-c", required=True, help="controller name")
    s.add_argument("--robot", default=None, help="robot name (default: anymal_c)")
    s.add_argument(
        "--scenario",
        default="flat",
        help="flat, rough, or EXPERIMENT[/SCENARIO] to take ground, friction, payload and disturbances from "
        "(e.g. slippery/mu0.1/+x/0N); default flat",
    )
    s.add_argument("--push-n", type=float, default=100.0, help="base push along world +x when toggled (N)")
    s.add_argument("--foot-force-n", type=float, default=30.0, help="downward swing-foot force when toggled (N)")
    s.add_argument("--seconds", type=float, default=None, help=argparse.SUPPRESS)  # smoke tests: close after
    s.set_defaults(fn=_cmd_viewer)

    s = sub.add_parser(
        "train",
        help="train the learned policy with PPO (needs the [train] extra); "
        "options are passed on, see `pedibench train --help`",
        add_help=False,
    )
    s.set_defaults(fn=None)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        if argv[:1] == ["train"]:
            return _cmd_train(None, argv[1:])
        args = parser.parse_args(argv)
        return args.fn(args)
    except PedibenchError as exc:
        print(f"pedibench: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # the file system refused a write (a figure, a video): the user's to fix, one line
        if exc.errno not in _USER_OS_ERRORS:
            raise
        where = f" {exc.filename}" if exc.filename else ""
        print(f"pedibench: error: cannot write{where}: {exc.strerror}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("pedibench: interrupted; finished rows are kept, rerun to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    sys.exit(main())
