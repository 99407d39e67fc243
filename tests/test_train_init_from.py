"""``train --init-from POLICY``: the PPO actor starts as a policy file (e.g. the distilled student)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")


def _student(tmp_path, seed: int = 0):
    """A small random policy file of the trained contract (256-128-128), with a non-trivial normaliser."""
    from pedibench.learned.distill import student_meta
    from pedibench.learned.policy import NumpyPolicy

    from pedibench.robots.model import load_robot

    robot = load_robot("anymal_c")
    rng = np.random.default_rng(seed)
    dims = [48, 256, 128, 128, 12]
    weights = [(rng.normal(0, 0.2, (o, i)), rng.normal(0, 0.1, o)) for i, o in zip(dims[:-1], dims[1:], strict=True)]
    pol = NumpyPolicy(weights, rng.normal(0, 0.5, 48), rng.uniform(0.2, 2.0, 48), student_meta(robot, dims[1:-1], {}))
    path = tmp_path / "student.npz"
    pol.save(path)
    return NumpyPolicy.load(path, robot.joint_names), path


def test_loaded_actor_computes_the_policy_files_action(tmp_path):
    import torch
    from pedibench.learned.env import EnvConfig, PedipulationEnv
    from pedibench.learned.train import TorchVecEnv, load_policy_into_actor, ppo_config
    from rsl_rl.algorithms import PPO
    from tensordict import TensorDict

    from pedibench.core.errors import PolicyFileError

    pol, _ = _student(tmp_path)
    env = PedipulationEnv(EnvConfig(num_envs=4, nthread=1), seed=0)
    try:
        venv = TorchVecEnv(env)
        alg = PPO.construct_algorithm(venv.get_observations(), venv, ppo_config(num_steps_per_env=4), "cpu")
        load_policy_into_actor(alg, pol, count=1000)
        obs = np.random.default_rng(1).normal(0, 1, (16, 48))
        td = TensorDict({"policy": torch.as_tensor(obs, dtype=torch.float32)}, batch_size=[16])
        with torch.no_grad():
            mean = alg.get_policy()(td).numpy()
        np.testing.assert_allclose(mean, pol(obs), rtol=0, atol=1e-4)  # float32 torch vs float64 numpy
        assert int(alg.critic.obs_normalizer.count) == 1000
        np.testing.assert_allclose(alg.critic.obs_normalizer.mean.numpy(), pol.obs_mean, atol=1e-6)
        bad = type(pol)(pol.weights[:-1], pol.obs_mean, pol.obs_std, pol.meta.raw)
        with pytest.raises(PolicyFileError, match="layers"):
            load_policy_into_actor(alg, bad, count=1000)
    finally:
        env.close()


def test_init_from_run_starts_at_the_policy_and_resumes_bit_for_bit(tmp_path):
    import torch
    from pedibench.learned.train import main

    pol, path = _student(tmp_path)
    straight, split = tmp_path / "straight", tmp_path / "split"
    init = ["--quick", "--init-from", str(path)]
    assert main([*init, "--iterations", "2", "--log-dir", str(straight)]) == 0
    assert main([*init, "--iterations", "1", "--log-dir", str(split)]) == 0
    assert main(["--quick", "--iterations", "1", "--log-dir", str(split), "--resume", str(split / "latest.pt")]) == 0
    a = torch.load(straight / "latest.pt", weights_only=False, map_location="cpu")["actor_state_dict"]
    b = torch.load(split / "latest.pt", weights_only=False, map_location="cpu")["actor_state_dict"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    # two small PPO updates move the actor only a little away from the policy file
    first = torch.load(split / "model_0.pt", weights_only=False, map_location="cpu")["actor_state_dict"]
    w0 = first["mlp.0.weight"].double().numpy()
    assert np.max(np.abs(w0 - pol.weights[0][0])) < 0.05
    with pytest.raises(SystemExit, match="--init-from starts a fresh run"):
        main([*init, "--log-dir", str(split), "--resume", str(split / "latest.pt")])
