"""Fidelity profiles: what the robot gives a controller (sensing, estimation, actuation).

A profile is a small declarative TOML file (``pedibench/profiles/*.toml``, or any path) with three
tables, each optional; a missing field takes the *ideal* value, so an empty table is ideal:

- ``[sensing]``: joint encoder noise and quantisation, joint velocity and torque noise, IMU
  (gyro, accelerometer) white noise and per-episode constant bias, observation latency.
- ``[estimator]``: ``kind = "ground_truth"`` (the simulator's exact base state) or
  ``"kinematic_kf"`` (``pedibench.fidelity.estimator``: IMU + leg kinematics + contacts), and its tuning.
- ``[actuation]``: the drive model (``pedibench.fidelity.actuation``): torque-speed envelope with the
  joint velocity limit, command delay, joint viscous damping and Coulomb friction.

``ideal`` (every value zero, ground truth) is the default and runs the exact code path of a
benchmark without profiles, so its numbers are bit-identical to runs made before profiles existed.
Malformed files raise ``ProfileFileError`` naming the file, the field and the reason.
"""

from __future__ import annotations

import hashlib
import math
import re
import tomllib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from pedibench.core.errors import ExperimentFileError, UnknownNameError

PROFILES_DIR = Path(__file__).resolve().parents[1] / "profiles"
ESTIMATORS = ("ground_truth", "kinematic_kf")
_PLAIN_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")


class ProfileFileError(ExperimentFileError):
    """A malformed profile file; ``path`` and ``field`` say where (same shape as experiment errors)."""


@dataclass(frozen=True)
class SensingConfig:
    """Sensor models; every noise is the standard deviation of a zero-mean Gaussian per sample.

    Samples are taken at every physics step (400 Hz). The joint encoder is quantised to
    ``joint_pos_resolution_rad`` after its noise is added. IMU biases are drawn once per episode
    (standard deviation ``*_bias_*``) and stay constant. ``latency_s`` delays everything the
    estimator and controller receive (a whole number of physics steps).
    """

    joint_pos_noise_rad: float = 0.0
    joint_pos_resolution_rad: float = 0.0
    joint_vel_noise_rad_s: float = 0.0
    joint_torque_noise_nm: float = 0.0
    gyro_noise_rad_s: float = 0.0
    gyro_bias_rad_s: float = 0.0
    accel_noise_m_s2: float = 0.0
    accel_bias_m_s2: float = 0.0
    latency_s: float = 0.0

    @property
    def is_ideal(self) -> bool:
        return all(getattr(self, f.name) == 0.0 for f in fields(self))


@dataclass(frozen=True)
class EstimatorConfig:
    """Base-state estimator and its tuning (used by ``kinematic_kf`` only).

    Noise figures are standard deviations: ``accel_process_noise_m_s2`` the IMU acceleration in the
    prediction, ``stance_foot_noise_m_s`` / ``swing_foot_noise_m_s`` the random walk of a foot
    position state while in / out of contact, ``kinematics_noise_m`` the leg-kinematics foot
    position, ``leg_velocity_noise_m_s`` the base velocity from a stance leg. The attitude filter
    is a complementary (Mahony) filter: ``attitude_gain_1_s`` pulls roll and pitch towards the
    accelerometer's gravity direction, ``gyro_bias_gain_1_s2`` integrates the gyro bias.

    ``slip_gate_chi2`` is the per-foot slip gate (0 turns it off): a contact foot whose leg-velocity
    innovation has a squared Mahalanobis distance above it is taken as slipping for that sample (its
    velocity measurement is dropped and its foothold may move as in swing). Were the innovation
    Gaussian as modelled, it would be chi-square with 3 degrees of freedom (99 % point 11.34); 25 was
    chosen by measurement on the close-range episodes (docs/realism.md): lower gates drop legs on
    modelling error, not slip, and drift more.

    Timing of the contact trust: a foot counts as a stance foot only ``touchdown_trust_delay_s`` after
    its touchdown (it still skids and bounces at impact), except in the first ``landing_trust_s`` after
    reset (the robot settling onto the feet it starts on), where a contact counts at once.

    ``vertical_leg_velocity`` = false leaves the vertical component of the stance legs' base velocity
    out of the update (horizontal kept): in contact the foot dips and rebounds with the contact's
    compression (docs/realism.md), and that motion, read as base motion, drifts the height; the
    vertical velocity then comes from the IMU and the legs' relative positions.

    ``ground_height_noise_m`` > 0 adds, for every stance foot, the measurement "this foothold lies on
    the ground level the robot started on" with that standard deviation (the foot-height measurement
    of the MIT Cheetah 3 filter): it bounds the height drift of leg odometry while walking; on uneven
    ground the standard deviation should cover the terrain's height spread. 0 turns it off.

    ``latency_compensation``: the state given to the controller is predicted forward from the newest
    sample the estimator has seen to the controller's time (the observation latency), with the
    estimated velocities (``pedibench.fidelity.estimator.predict_state``).
    """

    kind: str = "ground_truth"
    accel_process_noise_m_s2: float = 0.5
    stance_foot_noise_m_s: float = 0.002
    swing_foot_noise_m_s: float = 2.0
    kinematics_noise_m: float = 0.005
    leg_velocity_noise_m_s: float = 0.05
    attitude_gain_1_s: float = 0.5
    gyro_bias_gain_1_s2: float = 0.02
    slip_gate_chi2: float = 25.0
    touchdown_trust_delay_s: float = 0.06
    landing_trust_s: float = 0.2
    vertical_leg_velocity: bool = True
    ground_height_noise_m: float = 0.0
    latency_compensation: bool = False

    @property
    def is_ideal(self) -> bool:
        return self.kind == "ground_truth"


@dataclass(frozen=True)
class ActuationConfig:
    """The drive model; all zero = ideal PD joints inside ``mj_step``.

    ``velocity_limit_rad_s`` > 0 turns on the torque-speed envelope: full torque (the joint's
    effort limit) up to ``full_torque_speed_rad_s``, then falling linearly to zero at the
    velocity limit, and braking beyond it. ``command_delay_s`` delays every command from the
    controller to the drive. ``damping_nm_s_per_rad`` and ``friction_nm`` are the joint's
    viscous damping and Coulomb friction (MuJoCo ``damping`` and ``frictionloss``).
    """

    velocity_limit_rad_s: float = 0.0
    full_torque_speed_rad_s: float = 0.0
    command_delay_s: float = 0.0
    damping_nm_s_per_rad: float = 0.0
    friction_nm: float = 0.0

    @property
    def drive_in_python(self) -> bool:
        """Whether the PD must run per physics step in Python (envelope or delay)."""
        return self.velocity_limit_rad_s > 0 or self.command_delay_s > 0

    @property
    def is_ideal(self) -> bool:
        return all(getattr(self, f.name) == 0.0 for f in fields(self))


@dataclass(frozen=True)
class Profile:
    name: str = "ideal"
    description: str = ""
    sensing: SensingConfig = field(default_factory=SensingConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    actuation: ActuationConfig = field(default_factory=ActuationConfig)
    path: str = ""  # where it was loaded from ("" = built in)

    @property
    def is_ideal(self) -> bool:
        """True when nothing differs from the simulator's exact world (the default code path)."""
        return self.sensing.is_ideal and self.estimator.is_ideal and self.actuation.is_ideal

    def values(self) -> dict:
        """Every resolved value (no name or path): two profiles with equal values run equal episodes."""
        return {k: asdict(getattr(self, k)) for k in ("sensing", "estimator", "actuation")}

    def digest(self) -> str:
        flat = _flat(self.values())
        if self.estimator.kind == "ground_truth":
            # The gate acts inside the filter only; leaving it out keeps the digest of ground-truth
            # profiles (every committed ideal table) what it was before the gate existed.
            for key in _FILTER_ONLY_FIELDS:
                flat.pop(key, None)
        for key, legacy in _LEGACY_VALUES.items():
            # A field at the value its behaviour had before the field existed changes nothing: leaving
            # it out keeps the digest of every profile (and results folder) made before it.
            if key in flat and flat[key] == legacy:
                del flat[key]
        return hashlib.sha256(repr(sorted(flat.items())).encode()).hexdigest()[:16]

    def provenance(self) -> dict:
        return {"name": self.name, "path": self.path, "digest": self.digest(), "values": self.values()}


IDEAL = Profile()
_FILTER_ONLY_FIELDS = ("estimator.slip_gate_chi2",)  # added after ideal tables were committed (see digest)
# Fields added later still, with the value that reproduces the behaviour from before each existed (see digest).
_LEGACY_VALUES = {
    "estimator.touchdown_trust_delay_s": 0.06,
    "estimator.landing_trust_s": 0.2,
    "estimator.vertical_leg_velocity": True,
    "estimator.ground_height_noise_m": 0.0,
    "estimator.latency_compensation": False,
}


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def list_profiles() -> list[str]:
    return sorted(p.stem for p in PROFILES_DIR.glob("*.toml"))


def resolve_profile(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists() or "/" in name_or_path:
        if not p.is_file():
            raise ProfileFileError(str(p), "", "file not found")
        return p
    cand = PROFILES_DIR / f"{name_or_path}.toml"
    if not cand.exists():
        raise UnknownNameError("profile", name_or_path, list_profiles())
    return cand


def load_profile(name_or_path: str | Profile | None) -> Profile:
    """A built-in profile by name (``ideal``, ``realistic``), or a profile file; None = ideal."""
    if name_or_path is None:
        return IDEAL
    if isinstance(name_or_path, Profile):
        return name_or_path
    path = resolve_profile(str(name_or_path))
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ProfileFileError(str(path), "", f"not valid TOML ({exc})") from None
    builtin = path.resolve().parent == PROFILES_DIR
    return parse_profile(raw, str(path) if not builtin else f"pedibench/profiles/{path.name}")


def _number(path: str, key: str, v: object, nonneg: bool = True) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ProfileFileError(path, key, f"expected a number, got {type(v).__name__} {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ProfileFileError(path, key, f"must be finite, got {v}")
    if nonneg and v < 0:
        raise ProfileFileError(path, key, f"must be >= 0, got {v}")
    return v


def _section(raw: dict, path: str, name: str, cls):
    table = raw.get(name, {})
    if not isinstance(table, dict):
        raise ProfileFileError(path, name, "must be a table")
    known = {f.name: f for f in fields(cls)}
    values: dict[str, object] = {}
    for key, v in table.items():
        where = f"{name}.{key}"
        if key not in known:
            raise ProfileFileError(path, where, f"unknown field; valid: {', '.join(known)}")
        if isinstance(known[key].default, bool):
            if not isinstance(v, bool):
                raise ProfileFileError(path, where, f"expected true or false, got {type(v).__name__} {v!r}")
            values[key] = v
        elif known[key].type == "str" or isinstance(known[key].default, str):
            if not isinstance(v, str):
                raise ProfileFileError(path, where, f"expected a string, got {type(v).__name__} {v!r}")
            values[key] = v
        else:
            values[key] = _number(path, where, v)
    return cls(**values)


def parse_profile(raw: dict, path: str) -> Profile:
    """Validate a parsed TOML profile; every error names the file and the field."""
    for key in raw:
        if key not in ("name", "description", "sensing", "estimator", "actuation"):
            raise ProfileFileError(path, key, "unknown field; valid: name, description, sensing, estimator, actuation")
    name = raw.get("name")
    if not isinstance(name, str) or not _PLAIN_NAME.fullmatch(name):
        raise ProfileFileError(path, "name", f"required: a plain name (letters, digits, _ - .), got {name!r}")
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise ProfileFileError(path, "description", f"expected a string, got {type(description).__name__}")
    sensing = _section(raw, path, "sensing", SensingConfig)
    estimator = _section(raw, path, "estimator", EstimatorConfig)
    actuation = _section(raw, path, "actuation", ActuationConfig)
    if estimator.kind not in ESTIMATORS:
        raise ProfileFileError(path, "estimator.kind", f"{estimator.kind!r} is not one of {', '.join(ESTIMATORS)}")
    a = actuation
    if a.velocity_limit_rad_s > 0 and not 0 <= a.full_torque_speed_rad_s < a.velocity_limit_rad_s:
        raise ProfileFileError(
            path,
            "actuation.full_torque_speed_rad_s",
            f"must be in [0, velocity_limit_rad_s = {a.velocity_limit_rad_s}), got {a.full_torque_speed_rad_s}",
        )
    if a.velocity_limit_rad_s == 0 and a.full_torque_speed_rad_s > 0:
        raise ProfileFileError(path, "actuation.full_torque_speed_rad_s", "needs velocity_limit_rad_s > 0")
    return Profile(
        name=name, description=description, sensing=sensing, estimator=estimator, actuation=actuation, path=path
    )
