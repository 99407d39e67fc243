"""Gymnasium envs (learned/gym_env.py): registration, check_env, single vs vector vs the training env."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from pedibench.learned.env import EnvConfig, PedipulationEnv  # noqa: E402
from pedibench.learned.gym_env import (  # noqa: E402
    ENV_ID,
    PedipulationGymEnv,
    PedipulationVectorEnv,
    register_envs,
)

from pedibench.core.errors import PedibenchError  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
# 0.2 s episodes: every world times out after 10 policy steps, so each test crosses an auto-reset.
SHORT = {"episode_s": 0.2}


def test_registered_make_passes_check_env():
    register_envs()
    register_envs()  # idempotent
    assert ENV_ID in gymnasium.registry
    env = gymnasium.make(ENV_ID, robot="anymal_c")
    assert isinstance(env.unwrapped, PedipulationGymEnv)
    assert env.observation_space.shape == (48,) and env.action_space.shape == (12,)
    check_env(env.unwrapped)  # raises AssertionError on any violation of the Env API
    obs, info = env.reset(seed=5)
    assert obs.dtype == np.float32 and obs in env.observation_space
    env.close()
    env.close()  # closing twice is allowed


def test_bad_options_are_one_line_errors():
    with pytest.raises(PedibenchError, match="unknown option"):
        PedipulationGymEnv(episode_sec=3.0)
    with pytest.raises(PedibenchError, match="num_envs"):
        PedipulationVectorEnv(num_envs=0)
    with pytest.raises(PedibenchError):
        PedipulationGymEnv(robot="no_such_robot")


def _single_rollout(actions, seed, **kw):
    env = PedipulationGymEnv(**kw)
    obs, _ = env.reset(seed=seed)
    out = {"obs": [obs], "rew": [], "te": [], "tr": [], "final": {}}
    for t, a in enumerate(actions):
        obs, r, te, tr, _ = env.step(a)
        out["rew"].append(r)
        out["te"].append(te)
        out["tr"].append(tr)
        if te or tr:
            out["final"][t] = obs  # the gymnasium single env returns the terminal observation ...
            obs, _ = env.reset()  # ... and the next episode starts on reset()
        out["obs"].append(obs)
    env.close()
    return out


def test_vector_env_of_one_world_equals_the_single_env_across_an_autoreset():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (14, 12)).astype(np.float32)
    single = _single_rollout(actions, seed=11, **SHORT)
    venv = PedipulationVectorEnv(num_envs=1, **SHORT)
    obs, _ = venv.reset(seed=11)
    np.testing.assert_array_equal(obs[0], single["obs"][0])
    finals = {}
    for t, a in enumerate(actions):
        obs, r, te, tr, info = venv.step(a[None])
        np.testing.assert_array_equal(obs[0], single["obs"][t + 1])
        assert r[0] == single["rew"][t]
        assert (te[0], tr[0]) == (single["te"][t], single["tr"][t])
        if "final_obs" in info and info["_final_obs"][0]:
            finals[t] = info["final_obs"][0]
    venv.close()
    assert sorted(finals) == sorted(single["final"]) == [9]  # the 0.2 s episode ends at step 10
    np.testing.assert_array_equal(finals[9], single["final"][9])
    assert np.abs(finals[9] - single["obs"][10]).max() > 1e-3  # terminal obs is not the new episode's


def test_vector_env_is_the_batched_training_env():
    """Same seed and actions: the vector env returns exactly PedipulationEnv's obs (as float32) and rewards."""
    n = 3
    cfg = EnvConfig(num_envs=n, **SHORT)
    ref = PedipulationEnv(cfg, seed=0)
    ref_obs = [ref.reset(7).copy()]
    venv = PedipulationVectorEnv(num_envs=n, **SHORT)
    obs, _ = venv.reset(seed=7)
    np.testing.assert_array_equal(obs, ref_obs[0].astype(np.float32))
    rng = np.random.default_rng(1)
    for _ in range(13):
        a = rng.uniform(-1, 1, (n, 12))
        o_ref, r_ref, te_ref, tr_ref, _ = ref.step(a)
        obs, r, te, tr, _ = venv.step(a)
        np.testing.assert_array_equal(obs, o_ref.astype(np.float32))
        np.testing.assert_array_equal(r, r_ref)
        np.testing.assert_array_equal(te, te_ref)
        np.testing.assert_array_equal(tr, tr_ref)
    ref.close()
    venv.close()


def test_final_obs_is_the_observation_the_episode_ended_in():
    """Noise off: the terminal obs equals what a longer-episode env (which does not reset) observes then."""
    rng = np.random.default_rng(2)
    actions = rng.uniform(-0.5, 0.5, (10, 2, 12))
    venv = PedipulationVectorEnv(num_envs=2, obs_noise=False, **SHORT)
    venv.reset(seed=3)
    longer = PedipulationEnv(EnvConfig(num_envs=2, obs_noise=False, episode_s=1.0), seed=0)
    longer.reset(3)
    for a in actions:
        _, _, _, tr, info = venv.step(a)
        o_long, *_ = longer.step(a)
    assert tr.all() and info["_final_obs"].all()
    np.testing.assert_array_equal(info["final_obs"], o_long.astype(np.float32))
    venv.close()
    longer.close()


def test_make_vec_uses_the_vector_entry_point():
    register_envs()
    envs = gymnasium.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point")
    assert isinstance(envs.unwrapped, PedipulationVectorEnv)
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (2, 48) and obs in envs.observation_space
    envs.close()


def test_policy_metadata_is_accepted_by_the_policy_contract_checks():
    from pedibench.learned.policy import validate_meta

    env = PedipulationGymEnv()
    meta = env.policy_metadata()
    validate_meta(meta, "gym env")  # raises PolicyFileError on any missing/invalid contract field
    np.testing.assert_allclose(meta["default_joint_pos_rad"], env.inner.default_joint_pos, atol=0)
    assert meta["action"]["scale"] == env.inner.cfg.action_scale
    env.close()


def test_random_rollout_example_runs():
    r = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "gym_random_rollout.py"), "--steps", "30", "--num-envs", "2"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert "mean reward per step" in r.stdout


def test_outside_policy_example_writes_a_file_the_onnx_controller_loads(tmp_path):
    pytest.importorskip("onnxruntime")
    from pedibench.control.protocol import make_controller
    from pedibench.robots.model import load_robot

    r = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "gym_outside_policy_onnx.py"), "--out", str(tmp_path)]
        + ["--steps", "20", "--no-benchmark"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    path = tmp_path / "my_policy.onnx"
    assert (tmp_path / "my_policy.onnx.json").exists()
    ctrl = make_controller(f"onnx:{path}", load_robot("anymal_c"))  # reads the side-car metadata
    env = PedipulationGymEnv()
    np.testing.assert_allclose(ctrl.meta.default_joint_pos_rad, env.inner.default_joint_pos, atol=1e-12)
    env.close()
