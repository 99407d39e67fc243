"""Policy file, numpy vs torch, ONNX round trip, controller (learned/policy.py, onnx_policy.py, controller.py)."""

import json

import numpy as np
import pytest
from pedibench.learned.env import EnvConfig
from pedibench.learned.observations import OBS_DIM, obs_slices
from pedibench.learned.policy import NumpyPolicy, policy_from_actor_state, policy_meta

from pedibench.errors import PolicyFileError
from pedibench.robot_model import load_robot


@pytest.fixture(scope="module")
def robot():
    return load_robot("anymal_c")


def _random_policy(robot, seed=0, hidden=(32, 16)):
    rng = np.random.default_rng(seed)
    dims = [OBS_DIM, *hidden, 12]
    weights = [
        (rng.normal(0, 0.3, (dims[i + 1], dims[i])), rng.normal(0, 0.1, dims[i + 1])) for i in range(len(dims) - 1)
    ]
    from pedibench.stance import three_leg_stance

    st = three_leg_stance(robot, 0.08, 0.06)
    meta = policy_meta(EnvConfig(), robot, st.joint_pos_rad, np.zeros(12), list(hidden), {"test": True})
    return NumpyPolicy(weights, rng.normal(0, 0.5, OBS_DIM), rng.uniform(0.5, 2.0, OBS_DIM), meta)


def test_save_load_round_trip(tmp_path, robot):
    pol = _random_policy(robot)
    p = tmp_path / "p.npz"
    pol.save(p)
    back = NumpyPolicy.load(p, robot.joint_names)
    obs = np.random.default_rng(1).normal(size=(7, OBS_DIM))
    np.testing.assert_allclose(back(obs), pol(obs), atol=1e-5)  # weights are stored as float32
    assert back.meta.joint_names == robot.joint_names
    assert back(obs[0]).shape == (12,)


def test_numpy_matches_torch_actor(robot):
    torch = pytest.importorskip("torch")
    from rsl_rl.models import MLPModel
    from tensordict import TensorDict

    torch.manual_seed(0)
    obs = TensorDict({"policy": torch.randn(64, OBS_DIM) * 2 + 0.5}, batch_size=[64])
    actor = MLPModel(
        obs,
        {"actor": ["policy"]},
        "actor",
        12,
        hidden_dims=[64, 32, 32],
        activation="elu",
        obs_normalization=True,
        distribution_cfg={"class_name": "rsl_rl.modules.GaussianDistribution", "init_std": 0.3},
    )
    actor.train()
    actor.update_normalization(obs)  # non-trivial normaliser statistics
    actor.eval()
    with torch.no_grad():
        ref = actor(obs).numpy()
    meta = policy_meta(EnvConfig(), robot, np.zeros(12), np.zeros(12), [64, 32, 32], {})
    pol = policy_from_actor_state(actor.state_dict(), meta)
    np.testing.assert_allclose(pol(obs["policy"].numpy().astype(float)), ref, atol=1e-5)
    assert np.abs(ref).max() > 1e-3  # not a trivially zero network


def test_corrupt_and_mismatched_files_raise_policy_file_error(tmp_path, robot):
    bad = tmp_path / "garbage.npz"
    bad.write_bytes(b"this is not a zip file")
    with pytest.raises(PolicyFileError, match="not a readable"):
        NumpyPolicy.load(bad)
    with pytest.raises(PolicyFileError, match="no such"):
        NumpyPolicy.load(tmp_path / "missing.npz")

    pol = _random_policy(robot)
    good = tmp_path / "good.npz"
    pol.save(good)
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}

    def write(name, **changes):
        p = tmp_path / name
        np.savez(p, **{**arrays, **changes})
        return p

    meta = json.loads(str(arrays["meta"]))
    wrong_names = dict(meta, joint_names=meta["joint_names"][::-1])
    with pytest.raises(PolicyFileError, match="joint order"):
        NumpyPolicy.load(write("names.npz", meta=np.array(json.dumps(wrong_names))), robot.joint_names)
    with pytest.raises(PolicyFileError, match="layer 0"):
        NumpyPolicy.load(write("size.npz", W0=arrays["W0"][:, :47]))
    with pytest.raises(PolicyFileError, match="metadata"):
        NumpyPolicy.load(write("meta.npz", meta=np.array("{not json")))
    with pytest.raises(PolicyFileError, match="output size"):
        NumpyPolicy.load(write("out.npz", W2=arrays["W2"][:11], b2=arrays["b2"][:11]))
    other_layout = dict(meta, obs_layout=[["x", 48]])
    with pytest.raises(PolicyFileError, match="layout"):
        NumpyPolicy.load(write("layout.npz", meta=np.array(json.dumps(other_layout))))


def test_onnx_round_trip(tmp_path, robot):
    pytest.importorskip("onnxruntime")
    from pedibench.learned.onnx_policy import OnnxPolicy, export_onnx

    pol = _random_policy(robot, seed=3)
    path = tmp_path / "p.onnx"
    export_onnx(pol, path)
    onx = OnnxPolicy(path, robot)
    rng = np.random.default_rng(4)
    for _ in range(5):
        o = rng.normal(size=OBS_DIM)
        np.testing.assert_allclose(onx(o), pol(o), atol=1e-4, rtol=1e-5)


def test_onnx_with_another_joint_order_is_remapped_by_name(tmp_path, robot):
    """An Isaac-Lab-style policy (joints type-major) must act exactly like the same policy in our order."""
    pytest.importorskip("onnxruntime")
    from pedibench.learned.onnx_policy import OnnxPolicy, export_onnx

    pol = _random_policy(robot, seed=5)
    names = list(robot.joint_names)
    theirs = [n for kind in ("HAA", "HFE", "KFE") for n in names if n.endswith(kind)]
    perm = np.array([names.index(n) for n in theirs])  # their joint i = our joint perm[i]
    obs_index = np.arange(OBS_DIM)
    sl = obs_slices()
    for blk in ("joint_pos_rel", "joint_vel", "last_action"):
        obs_index[sl[blk]] = sl[blk].start + perm
    W = [w.copy() for w, _ in pol.weights]
    b = [bb.copy() for _, bb in pol.weights]
    W[0] = W[0][:, obs_index]
    W[-1], b[-1] = W[-1][perm], b[-1][perm]
    meta = dict(
        pol.meta.raw,
        joint_names=theirs,
        default_joint_pos_rad=list(np.asarray(pol.meta.raw["default_joint_pos_rad"])[perm]),
    )
    theirs_pol = NumpyPolicy(list(zip(W, b, strict=True)), pol.obs_mean[obs_index], pol.obs_std[obs_index], meta)
    path = tmp_path / "isaac_order.onnx"
    export_onnx(theirs_pol, path)
    onx = OnnxPolicy(path, robot)
    np.testing.assert_allclose(onx.meta.default_joint_pos_rad, pol.meta.default_joint_pos_rad, atol=1e-12)
    o = np.random.default_rng(6).normal(size=OBS_DIM)
    np.testing.assert_allclose(onx(o), pol(o), atol=1e-4, rtol=1e-5)
    assert not np.allclose(theirs_pol(o), pol(o), atol=1e-3)  # without the remap the actions would differ


def test_onnx_without_metadata_is_refused(tmp_path, robot):
    pytest.importorskip("onnxruntime")
    import onnx
    from pedibench.learned.onnx_policy import OnnxPolicy, export_onnx

    path = tmp_path / "p.onnx"
    export_onnx(_random_policy(robot), path)
    m = onnx.load(str(path))
    del m.metadata_props[:]
    onnx.save(m, str(path))
    with pytest.raises(PolicyFileError, match="no policy metadata"):
        OnnxPolicy(path, robot)


def test_learned_controller_runs_prelude_then_policy(tmp_path, robot):
    from pedibench.learned.controller import make_learned

    from pedibench.frames import Frame
    from pedibench.world import Simulator, WorldConfig, steps_per_period

    p = tmp_path / "p.npz"
    _random_policy(robot, seed=7, hidden=(16,)).save(p)
    ctrl = make_learned(robot, str(p))
    assert ctrl.target_frame is Frame.WORLD and ctrl.control_dt_s == pytest.approx(0.02)
    sim = Simulator(WorldConfig())
    s = sim.reset()
    ctrl.reset(sim.robot, s)
    n = steps_per_period(sim.cfg.physics_dt_s, ctrl.control_dt_s)
    target = s.foot_pos_world[1] + np.array([0.1, 0.0, 0.15])
    phases = []
    for _ in range(55):  # 1.1 s: 50 prelude calls, then the policy
        s = sim.state()
        cmd = ctrl.compute(s, target)
        assert np.all(np.isfinite(cmd.joint_pos_target_rad)) and cmd.joint_pos_target_rad.shape == (12,)
        phases.append(cmd.info["phase"])
        sim.apply(cmd)
        sim.step(n)
    assert phases[0] == "stance_transition" and phases[-1] == "policy"
    assert phases.count("stance_transition") == 50
