"""A policy trained outside pedibench, in the Gymnasium env, comes back to the benchmark as ``onnx:PATH``.

    python examples/gym_outside_policy_onnx.py [--out out/outside_policy] [--no-benchmark]

The round trip for a policy you train with your own RL library on ``pedibench/Pedipulation-v0``:

1. Export your actor to ONNX: one float32 input (N, 48) -> actions (N, 12) (docs/policy_contract.md).
   With torch: ``torch.onnx.export(actor, torch.zeros(1, 48), "my_policy.onnx", input_names=["obs"],
   output_names=["actions"], dynamic_axes={"obs": {0: "N"}, "actions": {0: "N"}})``; put any observation
   normalisation inside the graph.
2. Write the env's ``policy_metadata()`` next to it as ``my_policy.onnx.json``: joint order, default pose,
   action scale and clip, start posture, exactly as the env you trained in used them.
3. ``pedibench run close_range_tracking -c onnx:my_policy.onnx``.

Here the shipped policy (``learned/policy.npz``) stands in for "your trained actor": it is written as a
plain ONNX graph without pedibench metadata, as a torch export would be, and then goes through steps 2-3.
Needs the [gym] and [onnx] extras: pip install -c constraints.txt -e '.[gym,onnx]'.
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np
import onnx
import onnxruntime as ort
from pedibench.learned.gym_env import ENV_ID, register_envs
from pedibench.learned.onnx_policy import export_onnx
from pedibench.learned.policy import DEFAULT_POLICY_PATH, NumpyPolicy


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="out/outside_policy", help="folder for the ONNX file and the benchmark run")
    p.add_argument("--steps", type=int, default=150, help="policy steps in the Gymnasium env (0.02 s each)")
    p.add_argument("--no-benchmark", action="store_true", help="skip step 3 (the pedibench run)")
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    onnx_path = out / "my_policy.onnx"

    # --- 1. "your" actor as a plain ONNX graph (stand-in: the shipped policy, its pedibench metadata removed)
    actor = NumpyPolicy.load(DEFAULT_POLICY_PATH)
    export_onnx(actor, onnx_path)
    model = onnx.load(str(onnx_path))
    del model.metadata_props[:]
    onnx.save(model, str(onnx_path))

    # --- 2. the metadata of the env it was trained in, as a side-car file
    register_envs()
    env = gymnasium.make(ENV_ID, robot="anymal_c", obs_noise=False)
    meta = env.unwrapped.policy_metadata(hidden_dims=tuple(actor.meta.raw.get("hidden_dims", ())))
    onnx_path.with_suffix(".onnx.json").write_text(json.dumps(meta, indent=2))
    print(f"wrote {onnx_path} and {onnx_path.name}.json")

    # The policy acting in the Gymnasium env, through onnxruntime, as your training code would run it.
    session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    obs, info = env.reset(seed=0)
    errors = []
    for _ in range(args.steps):
        action = session.run(None, {"obs": obs[None].astype(np.float32)})[0][0]
        obs, reward, terminated, truncated, info = env.step(action)
        errors.append(info["err_m"])
        if terminated or truncated:
            break
    env.close()
    print(
        f"gymnasium env: foot error {errors[0]:.3f} m at the first step, {errors[-1]:.3f} m after {len(errors)} steps"
    )

    # --- 3. back into the benchmark: the same harness, targets and metrics as every other controller
    if args.no_benchmark:
        return
    cmd = [sys.executable, "-m", "pedibench.cli", "run", "close_range_tracking", "--quick", "--no-progress"]
    cmd += ["-c", f"onnx:{onnx_path}", "--out", str(out / "results")]
    print("$ pedibench " + " ".join(cmd[3:]))
    subprocess.run(cmd, check=True)


if __name__ == "__main__":
    main()
