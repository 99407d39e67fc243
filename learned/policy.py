"""The shipped policy format: one ``.npz`` with MLP weights and JSON metadata, run with numpy.

File contents (``numpy.savez``, no pickles):

- ``meta``: a 0-d unicode array holding JSON (see ``PolicyMeta`` and docs/policy_contract.md):
  format, robot, joint_names (order of every per-joint vector), obs_layout, obs_scales,
  action (type, scale, clip), default_joint_pos_rad, torque_ff_nm, policy_dt_s,
  activation, start posture, provenance.
- ``obs_mean``, ``obs_std`` (n_obs,): the empirical observation normaliser,
  applied as (obs - mean) / (std + ``normalizer_eps``).
- ``W0, b0, W1, b1, ...``: dense layers, ``y = x @ W.T + b``, ELU between layers,
  linear output (the Gaussian mean; the policy is run noise-free).

Writing this file from a training checkpoint (and its command line) is in
``learned/export_policy.py``; this module reads, checks and runs it, and needs no torch.
"""

from __future__ import annotations

import dataclasses
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pedibench.core.errors import PolicyFileError

from .observations import OBS_SCALES, obs_dim, obs_layout

FORMAT = "pedibench-policy-v1"
DEFAULT_POLICY_PATH = Path(__file__).resolve().parent / "policy.npz"
# Where the training tools write by default: ./runs of the working directory, never the installed package.
RUNS_DIR = Path("runs")
# The only action the controller implements: q_target = default + scale * clip(a). Anything else (e.g. the
# paper's "joint_pos_delta_from_current") would run with the wrong semantics, so it is refused at load.
ACTION_TYPE = "joint_pos_offset_from_default"
START_POSTURES = ("nominal", "three_leg_stance")


class PolicyMetaError(PolicyFileError):
    """Policy metadata with a missing, mistyped or unsupported field; ``key`` is its dotted name."""

    def __init__(self, path: str, key: str, reason: str):
        self.key = key
        super().__init__(path, f"metadata {key!r}: {reason}")


@dataclass(frozen=True)
class PolicyMeta:
    """Parsed metadata; per-joint vectors are in ``joint_names`` order."""

    raw: dict

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self.raw["joint_names"])

    @property
    def default_joint_pos_rad(self) -> np.ndarray:
        return np.asarray(self.raw["default_joint_pos_rad"], float)

    @property
    def torque_ff_nm(self) -> np.ndarray:
        return np.asarray(self.raw.get("torque_ff_nm", [0.0] * len(self.joint_names)), float)

    @property
    def action_scale(self) -> float:
        return float(self.raw["action"]["scale"])

    @property
    def action_clip(self) -> float:
        return float(self.raw["action"].get("clip", np.inf))

    @property
    def policy_dt_s(self) -> float:
        return float(self.raw["policy_dt_s"])


def _elu(x: np.ndarray) -> np.ndarray:
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0.0)))


class NumpyPolicy:
    """Deterministic MLP forward: ``policy(obs (n_obs,) or (N, n_obs)) -> actions (n_joints,) or (N, n_joints)``."""

    def __init__(self, weights: list[tuple[np.ndarray, np.ndarray]], obs_mean, obs_std, meta: dict):
        self.weights = [(np.asarray(W, float), np.asarray(b, float)) for W, b in weights]
        self.obs_mean = np.asarray(obs_mean, float)
        self.obs_std = np.asarray(obs_std, float)
        self.meta = PolicyMeta(meta)
        self.eps = float(meta.get("normalizer_eps", 1e-2))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = (np.asarray(obs, float) - self.obs_mean) / (self.obs_std + self.eps)
        for k, (W, b) in enumerate(self.weights):
            x = x @ W.T + b
            if k < len(self.weights) - 1:
                x = _elu(x)
        return x

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> None:
        arrays = {"meta": np.array(json.dumps(self.meta.raw)), "obs_mean": self.obs_mean, "obs_std": self.obs_std}
        for k, (W, b) in enumerate(self.weights):
            arrays[f"W{k}"] = W.astype(np.float32)
            arrays[f"b{k}"] = b.astype(np.float32)
        np.savez_compressed(path, **arrays)  # type: ignore[arg-type]  # numpy's stub types **kwds as allow_pickle

    @classmethod
    def load(cls, path: str | Path, joint_names: tuple[str, ...] | None = None) -> NumpyPolicy:
        """Read and validate a policy file; raises ``PolicyFileError`` with the reason."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                files = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise PolicyFileError(str(path), "no such policy file") from None
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
            raise PolicyFileError(str(path), f"not a readable .npz policy ({e})") from None
        try:
            meta = json.loads(str(files["meta"]))
        except (KeyError, json.JSONDecodeError) as e:
            raise PolicyFileError(str(path), f"missing or corrupt metadata ({e})") from None
        validate_meta(meta, str(path))  # before the arrays: a file of another format should say so
        n_layers = len([k for k in files if k.startswith("W")])
        try:
            weights = [(files[f"W{k}"], files[f"b{k}"]) for k in range(n_layers)]
            obs_mean, obs_std = files["obs_mean"], files["obs_std"]
        except KeyError as e:
            raise PolicyFileError(str(path), f"missing array {e}") from None
        validate(weights, obs_mean, obs_std, meta, str(path), joint_names)
        return cls(weights, obs_mean, obs_std, meta)


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _field(meta: dict, key: str, where: str, kind: type, optional: bool = False):
    """``meta[a][b]`` for ``key = "a.b"``; missing or of the wrong JSON type -> ``PolicyMetaError`` naming ``key``."""
    node = meta
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            if optional:
                return None
            raise PolicyMetaError(where, key, "missing (docs/policy_contract.md lists the required fields)")
        node = node[part]
    if not (_is_number(node) if kind is float else isinstance(node, kind)):
        raise PolicyMetaError(where, key, f"{node!r} is a JSON {type(node).__name__}, expected a {kind.__name__}")
    return node


def _positive(meta: dict, key: str, where: str, optional: bool = False, zero_ok: bool = False, inf_ok: bool = False):
    v = _field(meta, key, where, float, optional)
    if v is not None and not ((v >= 0 if zero_ok else v > 0) and (inf_ok or np.isfinite(v))):
        want = ("" if inf_ok else "finite ") + ("number >= 0" if zero_ok else "number > 0")
        raise PolicyMetaError(where, key, f"{v} is out of range (expected a {want})")
    return v


def validate_meta(meta, where: str) -> dict:
    """Contract checks on policy metadata, shared by the ``.npz`` and the ONNX loader; returns ``meta``.

    Checks the format, the observation layout, the presence and JSON types of
    every field the controller reads, and that the action type and the start
    posture are ones pedibench implements (anything else would run with the
    wrong semantics). Raises ``PolicyFileError``: ``PolicyMetaError`` naming
    the key where a field is at fault.
    """
    if not isinstance(meta, dict):
        raise PolicyFileError(where, f"metadata is a JSON {type(meta).__name__}, expected an object")
    if meta.get("format") != FORMAT:
        raise PolicyMetaError(where, "format", f"{meta.get('format')!r}, expected {FORMAT!r}")
    names = _field(meta, "joint_names", where, list)
    if not names or not all(isinstance(n, str) for n in names) or len(set(names)) != len(names):
        raise PolicyMetaError(where, "joint_names", f"{names} is not a list of distinct joint names")
    layout = _field(meta, "obs_layout", where, list)
    ours = obs_layout(len(names))  # the block sizes follow the joint count
    if [tuple(x) if isinstance(x, list) else x for x in layout] != [tuple(x) for x in ours]:
        raise PolicyMetaError(where, "obs_layout", f"{layout} differs from pedibench's {list(ours)}")
    scales = _field(meta, "obs_scales", where, dict, optional=True) or {}
    for blk in scales:
        if blk not in OBS_SCALES:
            raise PolicyMetaError(where, f"obs_scales.{blk}", f"not an observation block ({list(OBS_SCALES)})")
        _positive(scales, blk, where)
    for key, optional in (("default_joint_pos_rad", False), ("torque_ff_nm", True)):
        v = _field(meta, key, where, list, optional)
        if v is not None and (len(v) != len(names) or not all(_is_number(x) and np.isfinite(x) for x in v)):
            raise PolicyMetaError(where, key, f"expected {len(names)} finite numbers in joint_names order, got {v}")
    _field(meta, "action", where, dict)
    if (a_type := _field(meta, "action.type", where, str)) != ACTION_TYPE:
        raise PolicyMetaError(
            where, "action.type", f"{a_type!r} is not supported; pedibench runs only {ACTION_TYPE!r} policies"
        )
    _positive(meta, "action.scale", where)
    _positive(meta, "action.clip", where, optional=True, inf_ok=True)
    _positive(meta, "policy_dt_s", where)
    _positive(meta, "normalizer_eps", where, optional=True, zero_ok=True)
    _field(meta, "start", where, dict)
    if (posture := _field(meta, "start.posture", where, str)) not in START_POSTURES:
        raise PolicyMetaError(where, "start.posture", f"{posture!r} is not one of {list(START_POSTURES)}")
    if posture == "three_leg_stance":
        _positive(meta, "start.lift_m", where, zero_ok=True)
        _positive(meta, "start.margin_m", where, zero_ok=True)
        _positive(meta, "start.transition_shift_s", where, optional=True)
        _positive(meta, "start.transition_lift_s", where, optional=True)
    return meta


def validate(weights, obs_mean, obs_std, meta: dict, where: str, joint_names: tuple[str, ...] | None = None) -> None:
    """Checks of a ``.npz`` policy: metadata (``validate_meta``), then arrays; raise ``PolicyFileError``."""
    validate_meta(meta, where)
    if not weights:
        raise PolicyFileError(where, "no layers")
    if meta.get("obs_scales") != OBS_SCALES:  # numpy policies run unconverted; only onnx: rescales
        raise PolicyMetaError(
            where, "obs_scales", f"{meta.get('obs_scales')} differ from {OBS_SCALES} (a .npz must match exactly)"
        )
    names = tuple(meta["joint_names"])
    if joint_names is not None and names != tuple(joint_names):
        raise PolicyFileError(where, f"joint order {names} does not match the robot's {tuple(joint_names)}")
    n_act = len(names)
    n_obs = obs_dim(n_act)
    if np.shape(obs_mean) != (n_obs,) or np.shape(obs_std) != (n_obs,):
        raise PolicyFileError(
            where, f"normaliser shapes {np.shape(obs_mean)}, {np.shape(obs_std)}; expected ({n_obs},)"
        )
    n_in = n_obs
    for k, (W, b) in enumerate(weights):
        if W.ndim != 2 or W.shape[1] != n_in or b.shape != (W.shape[0],):
            raise PolicyFileError(where, f"layer {k} has W {W.shape}, b {b.shape}; expected input size {n_in}")
        n_in = W.shape[0]
    if n_in != n_act:
        raise PolicyFileError(where, f"output size {n_in} != number of joints {n_act}")
    arrays = [obs_mean, obs_std] + [a for wb in weights for a in wb]
    if not all(np.all(np.isfinite(a)) for a in arrays):
        raise PolicyFileError(where, "non-finite weights")


# ------------------------------------------------------------------ weight averaging
def average_policies(policies: list[NumpyPolicy], names: list[str], provenance: dict) -> NumpyPolicy:
    """The weight average of checkpoints of one training run (stochastic weight averaging; not in the paper).

    Every layer is the mean of the policies' layers. The first one is averaged with each policy's observation
    normaliser folded in, so its affine map of the raw observation is exactly the mean of theirs; it is then
    written against the mean normaliser. Meant for nearby checkpoints of one run (averaging unrelated networks
    gives nonsense); only their metadata is checked, which must agree except the provenance (replaced by
    ``provenance``). ``names`` label the policies in errors. Raises ``PolicyFileError``.
    """
    if len(policies) < 2 or len(names) != len(policies):
        raise ValueError(f"average_policies: {len(policies)} policies, {len(names)} names; need two or more of each")
    ref = {k: v for k, v in policies[0].meta.raw.items() if k != "provenance"}
    shapes = [W.shape for W, _ in policies[0].weights]
    for pol, name in zip(policies[1:], names[1:], strict=True):
        if {k: v for k, v in pol.meta.raw.items() if k != "provenance"} != ref:
            raise PolicyFileError(name, f"metadata differs from {names[0]}'s: not checkpoints of one run")
        if [W.shape for W, _ in pol.weights] != shapes:
            raise PolicyFileError(name, f"layers {[W.shape for W, _ in pol.weights]}, {names[0]} has {shapes}")
    eps = policies[0].eps
    # first layer on the raw observation: W0 (o - m) / (s + eps) + b0 = A o + c
    A = [p.weights[0][0] / (p.obs_std + eps) for p in policies]
    c = [p.weights[0][1] - a @ p.obs_mean for p, a in zip(policies, A, strict=True)]
    mean_m = np.mean([p.obs_mean for p in policies], axis=0)
    mean_s = np.mean([p.obs_std for p in policies], axis=0)
    A_bar, c_bar = np.mean(A, axis=0), np.mean(c, axis=0)
    weights = [(A_bar * (mean_s + eps), c_bar + A_bar @ mean_m)]
    for k in range(1, len(shapes)):
        weights.append(
            (np.mean([p.weights[k][0] for p in policies], axis=0), np.mean([p.weights[k][1] for p in policies], axis=0))
        )
    return NumpyPolicy(weights, mean_m, mean_s, ref | {"provenance": provenance})


# ------------------------------------------------------------------ metadata of a trained policy
def policy_meta(env_cfg, robot, default_joint_pos, torque_ff, hidden_dims, provenance: dict) -> dict:
    """Metadata dict for a policy trained with ``learned.env`` settings ``env_cfg`` (dict or EnvConfig)."""
    cfg = env_cfg if isinstance(env_cfg, dict) else dataclasses.asdict(env_cfg)
    return {
        "format": FORMAT,
        "robot": robot.spec.name,
        "joint_names": list(robot.joint_names),
        "obs_layout": [list(x) for x in obs_layout(robot.spec.n_joints)],
        "obs_scales": OBS_SCALES,
        "obs_frame": "base (B): all vectors in the base frame; quaternion order w,x,y,z",
        "command": f"{robot.spec.foot_frames[robot.spec.swing_index]} frame target minus base origin, in B, m",
        "action": {
            "type": ACTION_TYPE,
            "scale": float(cfg["action_scale"]),
            "clip": float(cfg["action_clip"]),
            "formula": "q_target = default_joint_pos_rad + scale * clip(a, -clip, clip)",
        },
        "default_joint_pos_rad": [float(x) for x in default_joint_pos],
        "torque_ff_nm": [float(x) for x in torque_ff],
        "pd_gains": {
            "kp_nm_per_rad": float(robot.spec.kp_nm_per_rad),
            "kd_nm_s_per_rad": float(robot.spec.kd_nm_s_per_rad),
        },
        "policy_dt_s": float(cfg["physics_dt_s"]) * int(cfg["decimation"]),
        "train_physics_dt_s": float(cfg["physics_dt_s"]),
        "activation": "elu",
        "hidden_dims": list(hidden_dims),
        "normalizer_eps": 1e-2,
        "start": {
            "posture": "three_leg_stance",
            "lift_m": float(cfg["stance_lift_m"]),
            "margin_m": float(cfg["stance_margin_m"]),
            "transition_shift_s": 0.6,
            "transition_lift_s": 0.4,
        },
        "noise_free": True,
        "provenance": provenance,
    }
