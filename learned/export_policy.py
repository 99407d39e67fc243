"""Export a ``learned.train`` checkpoint to the shipped policy file (and optionally ONNX); needs torch.

Kept apart from ``policy.py`` (the file format and the numpy MLP), which the
controllers import: this module imports ``onnx_policy`` and with it the
controller, so in ``policy.py`` it closed the import circle
policy -> onnx_policy -> controller -> policy.

Command line::

    python -m pedibench.learned.export_policy CHECKPOINT.pt [--out runs/policy.npz] [--onnx out.onnx]
    python -m pedibench.learned.export_policy A.pt B.pt ... --out avg.npz   # their weight average
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pedibench.robots.model import load_robot
from pedibench.robots.spec import DEFAULT_ROBOT

from .observations import obs_dim
from .policy import RUNS_DIR, NumpyPolicy, average_policies, policy_meta

# Not the shipped learned/policy.npz: replacing that is a deliberate `--out learned/policy.npz`.
DEFAULT_EXPORT_PATH = RUNS_DIR / "policy.npz"


def policy_from_actor_state(state_dict: dict, meta: dict) -> NumpyPolicy:
    """Numpy policy from an rsl_rl ``MLPModel`` actor state dict (torch tensors)."""
    lin = sorted(
        {int(k.split(".")[1]) for k in state_dict if k.startswith("mlp.") and k.endswith(".weight")},
    )
    weights = [
        (
            state_dict[f"mlp.{i}.weight"].detach().cpu().double().numpy(),
            state_dict[f"mlp.{i}.bias"].detach().cpu().double().numpy(),
        )
        for i in lin
    ]
    if "obs_normalizer._mean" in state_dict:
        mean = state_dict["obs_normalizer._mean"].detach().cpu().double().numpy().reshape(-1)
        std = state_dict["obs_normalizer._std"].detach().cpu().double().numpy().reshape(-1)
    else:
        n_obs = obs_dim(len(meta["joint_names"]))
        mean, std = np.zeros(n_obs), np.ones(n_obs) - meta.get("normalizer_eps", 1e-2)
    return NumpyPolicy(weights, mean, std, meta)


def export_checkpoint(checkpoint: str | Path, out: str | Path = DEFAULT_EXPORT_PATH) -> NumpyPolicy:
    """Write the shipped ``.npz`` from a ``learned.train`` checkpoint (needs torch)."""
    return _save_checked(policy_from_checkpoint(checkpoint), out)


def export_average(checkpoints: list[str | Path], out: str | Path = DEFAULT_EXPORT_PATH) -> NumpyPolicy:
    """Write the weight average of several checkpoints of one run (``policy.average_policies``) as one ``.npz``."""
    pols = [policy_from_checkpoint(c) for c in checkpoints]
    prov = {
        "averaged": [p.meta.raw["provenance"] for p in pols],
        "how": "mean of the layers, first layer with each normaliser folded in (learned/policy.average_policies)",
    }
    return _save_checked(average_policies(pols, [str(c) for c in checkpoints], prov), out)


def _save_checked(pol: NumpyPolicy, out: str | Path) -> NumpyPolicy:
    """Write ``pol`` and read it back through the loader's checks (what a user of the file will get)."""
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    pol.save(out)
    return NumpyPolicy.load(out, pol.meta.joint_names)


def policy_from_checkpoint(checkpoint: str | Path) -> NumpyPolicy:
    """The numpy policy of a ``learned.train`` checkpoint (needs torch)."""
    import torch

    from pedibench.control.stance import three_leg_stance
    from pedibench.control.stand import static_stance_torques

    ck = torch.load(checkpoint, weights_only=False, map_location="cpu")
    env_cfg = ck["env_cfg"]
    robot = load_robot(ck.get("robot", DEFAULT_ROBOT))  # checkpoints so far hold no robot name: ANYmal C
    st = three_leg_stance(robot, env_cfg["stance_lift_m"], env_cfg["stance_margin_m"])
    ff = (
        static_stance_torques(robot, st.q_pin, st.stance_legs)
        if env_cfg.get("stance_feedforward", True)
        else np.zeros(robot.spec.n_joints)
    )
    sd = ck["actor_state_dict"]
    hidden = [
        int(sd[k].shape[0])
        for k in sorted(sd, key=lambda k: int(k.split(".")[1]) if k.startswith("mlp.") else -1)
        if k.startswith("mlp.") and k.endswith(".weight")
    ][:-1]
    prov = {
        "checkpoint": Path(checkpoint).name,
        "iteration": int(ck["iter"]),
        "total_env_steps": int(ck.get("total_steps", 0)),
        "train_wall_s": float(ck.get("wall_s", 0.0)),
        "curriculum_level": int(ck.get("curriculum_level", 0)),
    }
    return policy_from_actor_state(sd, policy_meta(env_cfg, robot, st.joint_pos_rad, ff, hidden, prov))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m pedibench.learned.export_policy",
        description="Export a checkpoint to the shipped policy file.",
    )
    p.add_argument(
        "checkpoint", nargs="+", help="checkpoint (.pt) written by pedibench train; several: their weight average"
    )
    p.add_argument("--out", default=str(DEFAULT_EXPORT_PATH), help="policy (.npz) to write")
    p.add_argument("--onnx", default=None, help="also write an ONNX file here")
    a = p.parse_args(argv)
    one = len(a.checkpoint) == 1
    pol = export_checkpoint(a.checkpoint[0], a.out) if one else export_average(a.checkpoint, a.out)
    print(f"wrote {a.out}: {pol.meta.raw['provenance']}")
    if a.onnx:
        from .onnx_policy import export_onnx

        export_onnx(pol, a.onnx)
        print(f"wrote {a.onnx}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
