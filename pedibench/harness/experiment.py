"""Declarative experiment definitions (``experiments/*.toml``): load, validate, expand.

An experiment is a set of *scenarios* (world + disturbances), optionally
expanded over a swept parameter, crossed with a set of *targets* (sampled
in the control frame). Each (scenario, target) pair is one episode. See
``experiments/README.md`` for the schema.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, overload

import numpy as np

from pedibench.core.errors import ExperimentFileError, OptionRangeError, UnknownNameError
from pedibench.harness.episode import EpisodeSpec
from pedibench.harness.scenes import SceneSpec, parse_scene_table, script
from pedibench.harness.target_path import PathSampler, TargetPath
from pedibench.robots.model import RobotModel
from pedibench.robots.spec import DEFAULT_ROBOT, ROBOTS
from pedibench.sim.world import ForceDisturbance, TwistPushes, WorldConfig, scaled_terrain


def _experiments_dir() -> Path:
    """The experiment files: package data ``pedibench/experiments`` in an installed wheel (pyproject.toml maps
    the top-level ``experiments/`` there), else the checkout's top-level ``experiments/`` (editable install)."""
    installed = Path(__file__).resolve().parents[1] / "experiments"
    return installed if installed.is_dir() else Path(__file__).resolve().parents[2] / "experiments"


EXPERIMENTS_DIR = _experiments_dir()
KINDS = ("tracking", "workspace", "step_response", "disturbance", "slippery", "payload", "scene", "loco")
SAMPLERS = ("none", "box", "grid", "list", "path", "random_path")
PATH_SAMPLERS = ("path", "random_path")  # moving targets (harness.target_path): the samplers of kind "loco"
SWEEP_PARAMS = ("base_force_n", "foot_force_n", "payload_kg", "friction")
_PLAIN_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,99}")  # the output folder: no path, no ".."
DIRECTIONS = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1), "-z": (0, 0, -1)}

# What an experiment file may ask for; beyond it the world cannot represent the run, or the run cannot end.
# Files are written for ANYmal C: lengths are bounded before the robot's length_scale, masses and forces
# before its mass_scale (so the bounds scale with the robot, as the numbers do). docs/errors.md lists them.
MAX_DURATION_S = 3600.0
PHYSICS_DT_RANGE_S = (1e-4, 0.01)  # MuJoCo's step: finer never ends, coarser is not the PD the paper runs
MAX_FORCE_N = 1e4  # |push| on base or foot: ~20x ANYmal C's weight; a 1e4 N push is a fall, 3e4 N a flight
MAX_PAYLOAD_KG = 50.0  # about the robot's own mass, at its foot
MAX_FRICTION = 10.0
MAX_TARGET_M = 10.0  # |coordinate| of a target (control frame: from the base at start; world: from the origin)
MAX_TARGETS = 100_000  # targets per seed, whatever the sampler
MAX_SCENARIOS = 10_000  # scenarios after the sweep's expansion
MAX_EPISODES_PER_RUN = 50_000  # episodes x seeds x controllers of one run; --max-episodes N raises it
MAX_TARGET_SPEED_M_S = 5.0  # a moving target: faster than a quadruped's foot can follow by walking
MAX_PATH_M = 100.0  # a moving target's waypoints and lengths: the divergence envelope's horizontal reach


@dataclass(frozen=True)
class Scenario:
    name: str
    terrain: str = "flat"
    terrain_seed: int = 0
    friction: float = 1.0
    payload_kg: float = 0.0
    base_force_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    foot_force_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    force_start_s: float = 0.0
    force_duration_s: float = math.inf
    force_profile: str = "constant"
    twist_pushes: bool = False
    # (k, r): only targets i with i % k == r, so that several terrains share out one target set
    target_stride: tuple[int, int] | None = None
    params: tuple[tuple[str, object], ...] = ()  # swept values, for summaries and plots


@dataclass(frozen=True)
class TargetSet:
    sampler: str = "none"
    frame: str = "control"
    low: tuple[float, float, float] | None = None
    high: tuple[float, float, float] | None = None
    n: int = 0
    spacing_m: float = 0.0
    points: tuple[tuple[float, float, float], ...] = ()
    step_time_s: float = 0.0  # hold the foot where it starts until then, then jump to the target
    path: TargetPath | None = None  # sampler "path": one moving target, the same in every episode
    path_sampler: PathSampler | None = None  # sampler "random_path": a seeded path per episode


@dataclass(frozen=True)
class Experiment:
    name: str
    path: str
    kind: str
    description: str
    robot: str
    duration_s: float
    settle_s: float
    final_window_s: float
    physics_dt_s: float
    targets: TargetSet
    scenarios: tuple[Scenario, ...]
    record_series: bool = False
    reach_tol_m: float = 0.05
    paper: dict = field(default_factory=dict)
    raw: dict = field(default_factory=dict)
    scene: SceneSpec | None = None  # kind "scene": the [scene] table (pedibench.harness.scenes)

    # ------------------------------------------------------------- expansion
    def target_points(self, robot: RobotModel, seed: int) -> np.ndarray:
        """(N, 3) m targets in ``targets.frame`` (control frame by default)."""
        t = self.targets
        if self.scene is not None:  # scripted per episode (scene_episodes): one placeholder per episode
            return np.full((self.scene.n_episodes, 3), np.nan)
        if t.sampler == "none":
            return np.zeros((1, 3)) * np.nan  # placeholder: hold the start foot position
        if t.sampler == "list":
            return np.array(t.points, dtype=float)
        if t.sampler in PATH_SAMPLERS:  # where each moving target ends
            return np.array([p.waypoints_m[-1] for p in self.target_paths(seed)], dtype=float)
        low, high = np.array(t.low), np.array(t.high)
        if t.sampler == "box":
            return np.random.default_rng(seed).uniform(low, high, (t.n, 3))
        axes = [np.arange(lo, hi + 1e-9, t.spacing_m) for lo, hi in zip(low, high, strict=True)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)

    def target_paths(self, seed: int) -> list[TargetPath]:
        """The moving targets of kind "loco", one per target index, starting at ``settle_s``: seeded by
        (seed, index) only, so every controller and every scenario of an episode index meets the same path."""
        t = self.targets
        if t.path is not None:
            return [replace(t.path, start_s=self.settle_s)]
        if t.path_sampler is not None:
            return [t.path_sampler.sample(seed, i, self.settle_s) for i in range(t.n)]
        return []

    def _world(self, sc: Scenario, scene=None) -> WorldConfig:
        """The world of scenario ``sc`` (with a posed task scene, for scene experiments).

        The rough terrain is the paper's, scaled as a whole by the robot's length scale (heights, grid
        and patch: the same random field, so ANYmal C's terrain is exactly the paper's)."""
        return WorldConfig(
            robot=self.robot,
            physics_dt_s=self.physics_dt_s,
            terrain=scaled_terrain(sc.terrain, sc.terrain_seed, ROBOTS[self.robot].length_scale),
            friction=sc.friction,
            payload_kg=sc.payload_kg,
            scene=scene,
        )

    def nominal_swing_foot_control(self, robot: RobotModel) -> np.ndarray:
        q = robot.nominal_pin_q()
        return robot.foot_positions(q)[robot.spec.swing_index] - q[:3]

    def episodes(self, robot: RobotModel, seed: int) -> list[tuple[Scenario, int, EpisodeSpec, np.ndarray]]:
        """All (scenario, episode index, spec, target) of this experiment."""
        if self.scene is not None:
            return self._scene_episodes(robot, seed)
        points = self.target_points(robot, seed)
        paths = self.target_paths(seed)
        out = []
        for sc in self.scenarios:
            world = self._world(sc)
            dist: list = []
            if any(sc.base_force_n):
                dist.append(
                    ForceDisturbance("base", sc.base_force_n, sc.force_start_s, sc.force_duration_s, sc.force_profile)
                )
            if any(sc.foot_force_n):
                dist.append(
                    ForceDisturbance(
                        robot.spec.swing_leg, sc.foot_force_n, sc.force_start_s, sc.force_duration_s, sc.force_profile
                    )
                )
            if sc.twist_pushes:
                dist.append(TwistPushes(seed=seed))
            for i, p in enumerate(points):
                if sc.target_stride is not None and i % sc.target_stride[0] != sc.target_stride[1]:
                    continue
                if self.targets.sampler in ("none", *PATH_SAMPLERS):
                    targets: tuple = ()
                elif self.targets.step_time_s > 0:
                    start = tuple(self.nominal_swing_foot_control(robot))
                    targets = ((0.0, start), (self.targets.step_time_s, tuple(p)))
                else:
                    targets = ((0.0, tuple(p)),)
                path = paths[i] if paths else None
                spec = EpisodeSpec(
                    world=world,
                    duration_s=self.duration_s if path is None else path.end_s,  # a path ends its episode
                    targets=targets,
                    target_frame=self.targets.frame,
                    disturbances=tuple(dist),
                    seed=seed + i,
                    settle_s=self.settle_s,
                    final_window_s=self.final_window_s,
                    path=path,
                )
                out.append((sc, i, spec, p))
        return out

    def _scene_episodes(self, robot: RobotModel, seed: int) -> list[tuple[Scenario, int, EpisodeSpec, np.ndarray]]:
        """Scene episodes: a seeded object pose each, and the foot targets scripted relative to it (world frame).

        The schedule depends on the object's pose and the robot's nominal start only: it is the same for
        every controller. The target placeholder is NaN (the series and metrics hold the object's pose).
        """
        assert self.scene is not None
        base_z = robot.standing_base_height(robot.nominal_joint_pos_rad) + 0.002  # as Simulator.reset on flat ground
        foot0 = self.nominal_swing_foot_control(robot) + [0.0, 0.0, base_z]
        out = []
        for sc in self.scenarios:
            for i in range(self.scene.n_episodes):
                scene = self.scene.sample(seed, i)
                world = self._world(sc, scene)
                spec = EpisodeSpec(
                    world=world,
                    duration_s=self.duration_s,
                    targets=script(
                        scene,
                        foot0,
                        start_s=self.settle_s,
                        foot_to_sphere_m=robot.spec.foot_frame_to_sphere_centre_m,
                        sphere_radius_m=robot.foot_geoms[robot.spec.swing_index].radius_m,
                    ),
                    target_frame="world",
                    seed=seed + i,
                    settle_s=self.settle_s,
                    final_window_s=self.final_window_s,
                )
                out.append((sc, i, spec, np.full(3, np.nan)))
        return out


# ------------------------------------------------------------------ loading
def list_experiments() -> list[str]:
    return sorted(p.stem for p in EXPERIMENTS_DIR.glob("*.toml"))


def resolve(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.exists():
            raise ExperimentFileError(str(p), "", "file not found")
        return p
    cand = EXPERIMENTS_DIR / f"{name_or_path}.toml"
    if not cand.exists():
        raise UnknownNameError("experiment", name_or_path, list_experiments())
    return cand


def load_experiment(name_or_path: str, quick: bool = False, robot: str | None = None) -> Experiment:
    """Load and validate an experiment; ``quick`` applies its ``[quick]`` overrides.

    ``robot`` (a name in ``ROBOTS``) runs it on that robot instead of the file's ``robot``; lengths
    and masses are then scaled to it (``parse_experiment``)."""
    path = resolve(name_or_path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ExperimentFileError(str(path), "", f"not valid TOML ({exc})") from None
    return parse_experiment(raw, str(path), quick, robot)


class _Reader:
    """Typed access to a TOML table that names the offending field on error."""

    def __init__(self, table: dict, path: str, prefix: str):
        if not isinstance(table, dict):
            raise ExperimentFileError(path, prefix, "must be a table")
        self.t, self.path, self.prefix = table, path, prefix
        self.used: set[str] = set()

    def _err(self, key, msg):
        return ExperimentFileError(self.path, f"{self.prefix}{key}", msg)

    def get(self, key, kind, default=...):
        self.used.add(key)
        if key not in self.t:
            if default is ...:
                raise self._err(key, "required field missing")
            return default
        v = self.t[key]
        if kind is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if kind is float and not isinstance(v, float) or kind is not float and not isinstance(v, kind):
            raise self._err(key, f"expected {getattr(kind, '__name__', kind)}, got {type(v).__name__} {v!r}")
        if kind is float and math.isnan(v):
            raise self._err(key, "NaN is not allowed")
        return v

    def positive(self, key, default=...):
        v = self.get(key, float, default)
        if v is not None and not v > 0:
            raise self._err(key, f"must be > 0, got {v}")
        return v

    def vec3(self, key, default=...):
        v = self.get(key, list, default)
        if v is None or v is default:
            return v
        if len(v) != 3 or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v):
            raise self._err(key, f"expected 3 numbers, got {v!r}")
        if not all(math.isfinite(x) for x in v):
            raise self._err(key, f"must be finite, got {v!r}")
        return tuple(float(x) for x in v)

    def choice(self, key, options, default=...):
        v = self.get(key, str, default)
        if v not in options:
            raise self._err(key, f"{v!r} is not one of {', '.join(options)}")
        return v

    def finish(self):
        extra = set(self.t) - self.used
        if extra:
            raise self._err(sorted(extra)[0], "unknown field")


def _check_range(path: str, field: str, value: float, lo: float, hi: float, unit: str = "", open_lo: bool = False):
    """Refuse ``value`` outside [lo, hi] (``open_lo``: (lo, hi]) with the field and the allowed range."""
    if not (lo < value <= hi if open_lo else lo <= value <= hi):
        u = f" {unit}" if unit else ""
        raise ExperimentFileError(
            path, field, f"{value:g}{u} is out of range: allowed {'(' if open_lo else '['}{lo:g}, {hi:g}]{u}"
        )


def _check_vec(path: str, field: str, v: tuple[float, float, float], limit: float, unit: str) -> None:
    """Every component of ``v`` within [-limit, limit]; a force or target beyond it is not representable."""
    for axis, x in zip("xyz", v, strict=True):
        if abs(x) > limit:
            raise ExperimentFileError(
                path, field, f"{axis} = {x:g} {unit} is out of range: allowed [-{limit:g}, {limit:g}] {unit}"
            )


def _grid_count(low, high, spacing_m: float) -> int:
    """How many targets ``np.arange(lo, hi + 1e-9, spacing)`` per axis makes (target_points), not building them."""
    n = 1
    for lo, hi in zip(low, high, strict=True):
        n *= max(0, math.ceil((hi + 1e-9 - lo) / spacing_m))
    return n


def episodes_per_seed(exp: Experiment) -> tuple[int, str]:
    """The episodes of one controller and one seed, counted without building them, and the field that sets it."""
    t = exp.targets
    if exp.scene is not None:
        n, field = exp.scene.n_episodes, "scene.n_episodes"
    elif t.sampler == "grid":
        n, field = _grid_count(t.low, t.high, t.spacing_m), "targets.spacing_m"
    elif t.sampler == "list":
        n, field = len(t.points), "targets.points"
    elif t.n > 0:  # box, and samplers of n sampled targets
        n, field = t.n, "targets.n"
    else:
        n, field = 1, "scenario"
    if exp.scene is not None:
        return n * len(exp.scenarios), field
    total = sum(
        n if sc.target_stride is None else len(range(sc.target_stride[1], n, sc.target_stride[0]))
        for sc in exp.scenarios
    )
    return total, field


def check_episode_budget(exp: Experiment, n_seeds: int, n_controllers: int, max_episodes: int = MAX_EPISODES_PER_RUN):
    """Refuse a run of more than ``max_episodes`` episodes (``--max-episodes``), before anything is built or written."""
    if isinstance(max_episodes, bool) or not isinstance(max_episodes, int) or max_episodes < 1:
        raise OptionRangeError("--max-episodes", max_episodes, "an integer >= 1")
    per_seed, field = episodes_per_seed(exp)
    total = per_seed * n_seeds * n_controllers
    if total > max_episodes:
        raise ExperimentFileError(
            exp.path,
            field,
            f"{per_seed} episodes per seed ({len(exp.scenarios)} scenarios) x {n_seeds} seeds x {n_controllers} "
            f"controllers = {total} episodes: out of range, allowed [1, {max_episodes}] per run "
            "(--max-episodes N allows more)",
        )
    return total


def _target_stride(r: _Reader) -> tuple[int, int] | None:
    v = r.get("target_stride", list, None)
    if v is None:
        return None
    if len(v) != 2 or not all(isinstance(x, int) and not isinstance(x, bool) for x in v) or not 0 <= v[1] < v[0]:
        raise r._err("target_stride", f"expected [k, r] with 0 <= r < k (targets i with i % k == r), got {v!r}")
    return (v[0], v[1])


def _numbers(r: _Reader, key: str, n: int | None = None, default=...) -> list[float]:
    """A list of finite numbers (``n`` of them when given); errors name the field."""
    v = r.get(key, list, default)
    if n is not None and len(v) != n:
        raise r._err(key, f"expected {n} numbers, got {len(v)}: {v!r}")
    for i, x in enumerate(v):
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise r._err(f"{key}[{i}]", f"expected a number, got {x!r}")
        if not math.isfinite(x):
            raise r._err(f"{key}[{i}]", f"must be finite, got {x}")
    return [float(x) for x in v]


def _span(r: _Reader, key: str, lo: float = -math.inf, hi: float = math.inf, positive: bool = False):
    """A ``[low, high]`` range with low <= high, inside [lo, hi] (and > 0 with ``positive``)."""
    a, b = _numbers(r, key, 2)
    if a > b:
        raise r._err(key, f"low {a} must not exceed high {b}")
    if positive and a <= 0:
        raise r._err(key, f"must be > 0, got {[a, b]}")
    if a < lo or b > hi:
        raise r._err(key, f"must lie in [{lo:g}, {hi:g}], got {[a, b]}")
    return (a, b)


def _hold(r: _Reader, key: str, value: float, moving_s: float) -> float:
    if value < 0:
        raise r._err(key, f"must be >= 0, got {value}")
    if value > moving_s:
        raise r._err(key, f"a hold of {value:g} s is longer than the episode ({moving_s:g} s after settle_s)")
    return value


def _path_targets(r: _Reader, tgt: TargetSet, duration_s: float, settle_s: float, L: float) -> TargetSet:
    """The moving-target fields of ``[targets]`` (sampler path / random_path); lengths and speeds x ``L``."""
    moving_s = duration_s - settle_s
    if tgt.sampler == "path":
        pts = r.get("waypoints", list)
        if not pts:
            raise r._err("waypoints", "must list at least one waypoint")
        sub = _Reader({f"waypoints[{i}]": p for i, p in enumerate(pts)}, r.path, r.prefix)
        waypoints = tuple(sub.vec3(f"waypoints[{i}]") for i in range(len(pts)))
        for i, w in enumerate(waypoints):
            _check_vec(r.path, f"{r.prefix}waypoints[{i}]", w, MAX_PATH_M, "m")
        speeds = _numbers(r, "speeds_m_s", len(pts) - 1, [])
        for i, v in enumerate(speeds):
            if v <= 0:
                raise r._err(f"speeds_m_s[{i}]", f"must be > 0, got {v}")
            _check_range(r.path, f"{r.prefix}speeds_m_s[{i}]", v, 0.0, MAX_TARGET_SPEED_M_S, "m/s", open_lo=True)
        holds = _numbers(r, "holds_s", len(pts), [0.0] * len(pts))
        for i, h in enumerate(holds):
            _hold(r, f"holds_s[{i}]", h, moving_s)
        tp = TargetPath(waypoints, tuple(speeds), tuple(holds), settle_s)
        if tp.end_s > duration_s + 1e-9:
            raise r._err("waypoints", f"the path ends at {tp.end_s:.2f} s, after episode.duration_s {duration_s:g} s")
        return replace(tgt, path=tp.scaled(L))
    low, high = r.vec3("start_low"), r.vec3("start_high")
    _check_vec(r.path, f"{r.prefix}start_low", low, MAX_PATH_M, "m")
    _check_vec(r.path, f"{r.prefix}start_high", high, MAX_PATH_M, "m")
    if not all(lo <= hi for lo, hi in zip(low, high, strict=True)):
        raise r._err("start_low", f"start_low {low} must not exceed start_high {high} on any axis")
    n = r.get("n", int)
    if n < 1:
        raise r._err("n", f"must be >= 1, got {n}")
    ps = PathSampler(
        start_low=low,
        start_high=high,
        heading_deg=_span(r, "heading_deg", -180.0, 180.0),
        length_m=_span(r, "length_m", hi=MAX_PATH_M, positive=True),
        speed_m_s=_span(r, "speed_m_s", hi=MAX_TARGET_SPEED_M_S, positive=True),
        height_m=_span(r, "height_m"),
        hold_s=_hold(r, "hold_s", r.get("hold_s", float), moving_s),
        start_hold_s=_hold(r, "start_hold_s", r.get("start_hold_s", float, 0.0), moving_s),
        return_fraction=_span(r, "return_fraction", 0.0, 1.0) if "return_fraction" in r.t else (0.0, 0.0),
        return_hold_s=_hold(r, "return_hold_s", r.get("return_hold_s", float, 0.0), moving_s),
    )
    if ps.longest_s(settle_s) > duration_s + 1e-9:
        raise r._err(
            "length_m",
            f"the longest path ends at {ps.longest_s(settle_s):.2f} s, after episode.duration_s {duration_s:g} s",
        )
    return replace(tgt, n=n, path_sampler=ps.scaled(L))


def _check_scenario(path: str, prefix: str, sc: Scenario, duration_s: float, mass_scale: float) -> None:
    """The bounds of one scenario's seed, friction, payload and forces (``sc`` holds them scaled to the robot)."""
    M = mass_scale
    _check_range(path, f"{prefix}terrain_seed", sc.terrain_seed, 0, 2**32 - 1)
    _check_range(path, f"{prefix}friction", sc.friction, 0.0, MAX_FRICTION, open_lo=True)
    _check_range(path, f"{prefix}payload_kg", sc.payload_kg / M, 0.0, MAX_PAYLOAD_KG, "kg")
    _check_vec(path, f"{prefix}base_force_n", _scaled3(sc.base_force_n, 1.0 / M), MAX_FORCE_N, "N")
    _check_vec(path, f"{prefix}foot_force_n", _scaled3(sc.foot_force_n, 1.0 / M), MAX_FORCE_N, "N")
    _check_range(path, f"{prefix}force_start_s", sc.force_start_s, 0.0, duration_s, "s")


def _merge_quick(raw: dict, quick: bool) -> tuple[dict, Any]:
    """``raw`` with its ``[quick.TABLE]`` overrides applied under ``quick``, and ``quick.scenarios`` as given
    (None if absent; checked by ``_quick_scenarios`` once the scenarios are parsed)."""
    raw = {k: (dict(v) if isinstance(v, dict) else v) for k, v in raw.items()}
    q = dict(raw.pop("quick", {}))
    names = q.pop("scenarios", None)
    if quick and q:
        for section, over in q.items():
            if not isinstance(over, dict) or not isinstance(raw.get(section), dict):
                raise ExperimentFileError("", f"quick.{section}", "must override an existing table")
            raw[section].update(over)
    return raw, names


def _quick_scenarios(path: str, names: Any, known: list[str]) -> set[str]:
    """The scenario names ``quick.scenarios`` keeps, checked against the file's parsed scenarios ``known`` in
    both modes, so that a full run does not hide a file whose quick pass would fail."""
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        why = f"expected a non-empty list of scenario names, got {names!r}"
        raise ExperimentFileError(path, "quick.scenarios", why)
    unknown = [n for n in names if n not in known]
    if unknown or len(set(names)) != len(names):
        what = f"unknown scenario {unknown[0]!r}" if unknown else "a scenario named twice"
        raise ExperimentFileError(path, "quick.scenarios", f"{what}; the file's scenarios: {', '.join(known)}")
    return set(names)


@overload
def _scaled3(v: tuple[float, float, float], k: float) -> tuple[float, float, float]: ...
@overload
def _scaled3(v: None, k: float) -> None: ...
def _scaled3(v: tuple[float, float, float] | None, k: float) -> tuple[float, float, float] | None:
    return None if v is None else (v[0] * k, v[1] * k, v[2] * k)


def parse_experiment(raw: dict, path: str, quick: bool = False, robot_override: str | None = None) -> Experiment:
    """Validate an experiment table; with ``robot_override`` it runs on that robot.

    Experiment files are written for ANYmal C (experiments/README.md, "Robots"): every length
    (targets, grid spacing, terrain, scene layout) is multiplied by the robot's ``length_scale`` and
    every mass and force (payloads, pushes, foot forces, scene masses) by its ``mass_scale``, both
    exactly 1.0 for ANYmal C, so that its episodes are the file's numbers bit for bit.
    """
    if not isinstance(raw.get("quick", {}), dict):
        raise ExperimentFileError(path, "quick", "must be a table")
    try:
        merged, quick_scenarios = _merge_quick(raw, quick)
    except ExperimentFileError as exc:
        raise ExperimentFileError(path, exc.field, exc.reason) from None
    top = _Reader(merged, path, "")
    name = top.get("name", str)
    if not _PLAIN_NAME.fullmatch(name):
        raise ExperimentFileError(path, "name", f"{name!r} must be a plain file name (letters, digits, _ - .)")
    kind = top.choice("kind", KINDS)
    description = top.get("description", str, "")
    robot = top.get("robot", str, DEFAULT_ROBOT)
    if robot_override is not None:
        robot = robot_override
    if robot not in ROBOTS:
        if robot_override is not None:
            raise UnknownNameError("robot", robot, ROBOTS)
        raise ExperimentFileError(path, "robot", f"unknown robot {robot!r}; valid: {', '.join(ROBOTS)}")
    L, M = ROBOTS[robot].length_scale, ROBOTS[robot].mass_scale
    if robot != top.t.get("robot", DEFAULT_ROBOT):
        # run on another robot than the file's: the definition says so, so that its provenance does and a
        # results table of one robot is never resumed with another's rows (pedibench.harness.sweep compares it)
        raw = {**raw, "robot": robot}
    record_series = top.get("record_series", bool, kind == "scene")
    reach_tol = top.positive("reach_tol_m", 0.05)
    paper = top.get("paper", dict, {})
    top.get("oracles", bool, False)  # read by sweep.write_oracles from the raw definition

    ep = _Reader(top.get("episode", dict), path, "episode.")
    duration = ep.positive("duration_s")
    settle = ep.get("settle_s", float, 1.0)
    window = ep.positive("final_window_s", 0.2)
    dt = ep.positive("physics_dt_s", 0.0025)
    ep.finish()
    if not 0 <= settle < duration:
        raise ExperimentFileError(path, "episode.settle_s", f"must be in [0, duration_s), got {settle}")
    _check_range(path, "episode.duration_s", duration, 0.0, MAX_DURATION_S, "s", open_lo=True)
    _check_range(path, "episode.physics_dt_s", dt, *PHYSICS_DT_RANGE_S, "s")
    _check_range(path, "episode.final_window_s", window, 0.0, duration, "s", open_lo=True)

    scene = parse_scene_table(top.get("scene", dict), path, L, M) if kind == "scene" else None
    if scene is None and "scene" in merged:
        raise ExperimentFileError(path, "scene", f"only experiments of kind 'scene' have a [scene] table, not {kind!r}")
    if scene is not None and "targets" in merged:
        raise ExperimentFileError(path, "targets", "a scene scripts its targets relative to its object: no [targets]")
    if scene is not None and "sweep" in merged:
        raise ExperimentFileError(path, "sweep", "a scene experiment cannot be swept")
    tr = _Reader(top.get("targets", dict, {"sampler": "none"} if scene is not None else ...), path, "targets.")
    sampler = tr.choice("sampler", SAMPLERS)
    frame = tr.choice("frame", ("control", "world"), "control")
    tgt = TargetSet(sampler=sampler, frame=frame, step_time_s=tr.get("step_time_s", float, 0.0))
    _check_range(path, "targets.step_time_s", tgt.step_time_s, 0.0, duration, "s")
    if sampler in ("box", "grid"):
        low, high = tr.vec3("low"), tr.vec3("high")
        if not all(lo < hi for lo, hi in zip(low, high, strict=True)):
            raise ExperimentFileError(path, "targets.low", f"low {low} must be below high {high} on every axis")
        _check_vec(path, "targets.low", low, MAX_TARGET_M, "m")
        _check_vec(path, "targets.high", high, MAX_TARGET_M, "m")
        tgt = replace(tgt, low=_scaled3(low, L), high=_scaled3(high, L))
        if sampler == "box":
            n = tr.get("n", int)
            if n < 1:
                raise ExperimentFileError(path, "targets.n", f"must be >= 1, got {n}")
            _check_range(path, "targets.n", n, 1, MAX_TARGETS)
            tgt = replace(tgt, n=n)
        else:
            tgt = replace(tgt, spacing_m=tr.positive("spacing_m") * L)
            n_grid = _grid_count(tgt.low, tgt.high, tgt.spacing_m)
            if n_grid > MAX_TARGETS:
                raise ExperimentFileError(
                    path,
                    "targets.spacing_m",
                    f"{tgt.spacing_m / L:g} m makes a grid of {n_grid} targets: out of "
                    f"range, allowed [1, {MAX_TARGETS}] targets (a larger spacing)",
                )
    if sampler == "list":
        pts = tr.get("points", list)
        if not pts:
            raise ExperimentFileError(path, "targets.points", "must list at least one point")
        sub = _Reader({f"points[{i}]": p for i, p in enumerate(pts)}, path, "targets.")
        tgt = replace(tgt, points=tuple(_scaled3(sub.vec3(f"points[{i}]"), L) for i in range(len(pts))))
        _check_range(path, "targets.points", len(pts), 1, MAX_TARGETS)
        for i, p in enumerate(pts):
            _check_vec(path, f"targets.points[{i}]", p, MAX_TARGET_M, "m")
    if sampler in PATH_SAMPLERS:
        tgt = _path_targets(tr, tgt, duration, settle, L)
    if (kind == "loco") != (sampler in PATH_SAMPLERS):
        why = "a loco experiment moves its target: sampler path or random_path" if kind == "loco" else (
            f"moving targets (sampler {sampler!r}) belong to experiments of kind 'loco', not {kind!r}"
        )
        raise ExperimentFileError(path, "targets.sampler", why)
    tr.finish()

    scen_raw = top.get("scenario", list)
    if not scen_raw:
        raise ExperimentFileError(path, "scenario", "at least one [[scenario]] is required")
    scenarios = []
    for i, s in enumerate(scen_raw):
        r = _Reader(s, path, f"scenario[{i}].")
        sc = Scenario(
            name=r.get("name", str),
            terrain=r.choice("terrain", ("flat", "rough"), "flat"),
            terrain_seed=r.get("terrain_seed", int, 0),
            friction=r.positive("friction", 1.0),
            payload_kg=r.get("payload_kg", float, 0.0) * M,
            base_force_n=_scaled3(r.vec3("base_force_n", (0.0, 0.0, 0.0)), M),
            foot_force_n=_scaled3(r.vec3("foot_force_n", (0.0, 0.0, 0.0)), M),
            force_start_s=r.get("force_start_s", float, 0.0),
            force_duration_s=r.positive("force_duration_s", math.inf),
            force_profile=r.choice("force_profile", ("constant", "ramp", "half_sine"), "constant"),
            twist_pushes=r.get("twist_pushes", bool, False),
            target_stride=_target_stride(r),
        )
        r.finish()
        if sc.payload_kg < 0:
            raise ExperimentFileError(path, f"scenario[{i}].payload_kg", f"must be >= 0, got {sc.payload_kg}")
        _check_scenario(path, f"scenario[{i}].", sc, duration, M)
        scenarios.append(sc)
    if len({s.name for s in scenarios}) != len(scenarios):
        raise ExperimentFileError(path, "scenario", "scenario names must be unique")
    if quick_scenarios is not None:
        keep = _quick_scenarios(path, quick_scenarios, [s.name for s in scenarios])
        if quick:
            scenarios = [s for s in scenarios if s.name in keep]

    if "sweep" in merged:
        sw = _Reader(top.get("sweep", dict), path, "sweep.")
        param = sw.choice("param", SWEEP_PARAMS)
        expanded = []
        if param in ("base_force_n", "foot_force_n"):
            mags = sw.get("magnitudes_n", list)
            dirs = sw.get("directions", list)
            for j, m in enumerate(mags):
                if isinstance(m, bool) or not isinstance(m, int | float) or not math.isfinite(m):
                    raise ExperimentFileError(path, f"sweep.magnitudes_n[{j}]", f"expected a finite number, got {m!r}")
                _check_range(path, f"sweep.magnitudes_n[{j}]", abs(m), 0.0, MAX_FORCE_N, "N")
            _check_range(path, "sweep", len(scenarios) * len(dirs) * len(mags), 0, MAX_SCENARIOS)
            for d in dirs:
                if not isinstance(d, str) or d not in DIRECTIONS:
                    raise ExperimentFileError(path, "sweep.directions", f"{d!r} is not one of {', '.join(DIRECTIONS)}")
            for sc in scenarios:
                for d in dirs:
                    for m in mags:
                        mag = float(m) * M
                        f = tuple(mag * c for c in DIRECTIONS[d])
                        changes: dict[str, Any] = {
                            "name": f"{sc.name}/{d}/{mag:g}N",
                            "params": (("direction", d), ("force_n", mag)),
                            param: f,
                        }
                        expanded.append(replace(sc, **changes))
        else:
            values = sw.get("values", list)
            _check_range(path, "sweep", len(scenarios) * len(values), 0, MAX_SCENARIOS)
            for sc in scenarios:
                for v in values:
                    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                        raise ExperimentFileError(path, "sweep.values", f"invalid {param} value {v!r}")
                    if (param == "friction" and v <= 0) or v < 0:
                        raise ExperimentFileError(path, "sweep.values", f"invalid {param} value {v!r}")
                    hi, unit = (MAX_FRICTION, "") if param == "friction" else (MAX_PAYLOAD_KG, "kg")
                    _check_range(path, "sweep.values", float(v), 0.0, hi, unit)
                    val = float(v) * (M if param == "payload_kg" else 1.0)  # friction has no unit to scale
                    changes = {
                        "name": f"{sc.name}/{param}={val:g}",
                        "params": ((param, val),),
                        param: val,
                    }
                    expanded.append(replace(sc, **changes))
        sw.finish()
        if not expanded:
            raise ExperimentFileError(path, "sweep", "expands to no scenario")
        scenarios = expanded
    top.used |= {"sweep", "scenario", "episode", "targets", "scene"}
    top.finish()
    return Experiment(
        name=name,
        path=path,
        kind=kind,
        description=description,
        robot=robot,
        duration_s=duration,
        settle_s=settle,
        final_window_s=window,
        physics_dt_s=dt,
        targets=tgt,
        scenarios=tuple(scenarios),
        record_series=record_series,
        reach_tol_m=reach_tol,
        paper=paper,
        raw=raw,
        scene=scene,
    )
