"""Policy file, numpy vs torch, ONNX round trip, controller (learned/policy.py, onnx_policy.py, controller.py)."""

import json

import numpy as np
import pytest
from fakes import standing_state
from pedibench.learned.env import EnvConfig
from pedibench.learned.export_policy import policy_from_actor_state
from pedibench.learned.observations import obs_dim, obs_slices
from pedibench.learned.policy import NumpyPolicy, average_policies, policy_meta

from pedibench.core.errors import PolicyFileError
from pedibench.robots.model import load_robot

OBS_DIM = obs_dim(12)  # ANYmal C's 12 joints: the robot of every policy here


@pytest.fixture(scope="module")
def robot():
    return load_robot("anymal_c")


def _random_policy(robot, seed=0, hidden=(32, 16)):
    rng = np.random.default_rng(seed)
    dims = [OBS_DIM, *hidden, 12]
    weights = [
        (rng.normal(0, 0.3, (dims[i + 1], dims[i])), rng.normal(0, 0.1, dims[i + 1])) for i in range(len(dims) - 1)
    ]
    from pedibench.control.stance import three_leg_stance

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


def _first_layer(pol, obs):
    """Pre-activation of the first layer on raw observations."""
    W, b = pol.weights[0]
    return ((obs - pol.obs_mean) / (pol.obs_std + pol.eps)) @ W.T + b


def test_average_of_copies_is_the_policy_and_of_two_is_the_mean(robot):
    a, b = _random_policy(robot, seed=0), _random_policy(robot, seed=1)  # different normalisers too
    obs = np.random.default_rng(2).normal(size=(9, OBS_DIM))
    same = average_policies([a, a, a], ["a1", "a2", "a3"], {"avg": 3})
    np.testing.assert_allclose(same(obs), a(obs), atol=1e-9)
    assert same.meta.raw["provenance"] == {"avg": 3}
    avg = average_policies([a, b], ["a", "b"], {})
    # the first layer's affine map of the raw observation is the mean of theirs, with the normalisers folded in
    np.testing.assert_allclose(_first_layer(avg, obs), (_first_layer(a, obs) + _first_layer(b, obs)) / 2, atol=1e-9)
    for k in (1, 2):  # later layers: elementwise means
        np.testing.assert_allclose(avg.weights[k][0], (a.weights[k][0] + b.weights[k][0]) / 2, atol=0)
        np.testing.assert_allclose(avg.weights[k][1], (a.weights[k][1] + b.weights[k][1]) / 2, atol=0)
    np.testing.assert_allclose(avg.obs_mean, (a.obs_mean + b.obs_mean) / 2, atol=0)


def test_average_refuses_policies_of_different_runs(robot):
    a = _random_policy(robot)
    other_arch = _random_policy(robot, hidden=(16, 16))
    with pytest.raises(PolicyFileError, match="other.npz.*metadata differs from a.npz"):
        average_policies([a, other_arch], ["a.npz", "other.npz"], {})
    with pytest.raises(ValueError, match="need two or more"):
        average_policies([a], ["a.npz"], {})


def test_export_of_several_checkpoints_writes_their_average(tmp_path, robot):
    pytest.importorskip("torch")
    from pedibench.learned.export_policy import main, policy_from_checkpoint
    from pedibench.learned.train import main as train

    run = tmp_path / "run"  # a 2-iteration run of its own, a checkpoint after each iteration
    assert train(["--quick", "--log-dir", str(run), "--save-interval", "1"]) == 0
    cks = [str(run / "model_0.pt"), str(run / "model_1.pt")]
    out = tmp_path / "avg.npz"
    assert main([*cks, "--out", str(out)]) == 0
    avg = NumpyPolicy.load(out, robot.joint_names)
    assert [p["iteration"] for p in avg.meta.raw["provenance"]["averaged"]] == [0, 1]
    one = policy_from_checkpoint(cks[0])
    assert not np.allclose(one.weights[0][0], policy_from_checkpoint(cks[1]).weights[0][0])  # two distinct nets
    expect = average_policies([policy_from_checkpoint(c) for c in cks], cks, {})
    obs = np.random.default_rng(3).normal(size=(5, OBS_DIM))
    np.testing.assert_allclose(avg(obs), expect(obs), atol=1e-4)  # stored as float32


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
    sl = obs_slices(12)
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

    from pedibench.core.frames import Frame
    from pedibench.sim.world import Simulator, WorldConfig, steps_per_period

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


# ------------------------------------------------------------------ metadata validation (npz and ONNX alike)
def _without(d: dict, dotted: str) -> dict:
    """Deep copy of ``d`` with ``d[a][b]`` removed for ``dotted = "a.b"``."""
    d = json.loads(json.dumps(d))
    *parents, last = dotted.split(".")
    node = d
    for p in parents:
        node = node[p]
    del node[last]
    return d


def _with(d: dict, dotted: str, value) -> dict:
    d = json.loads(json.dumps(d))
    *parents, last = dotted.split(".")
    node = d
    for p in parents:
        node = node[p]
    node[last] = value
    return d


META_ERRORS = {
    # case: (metadata change, key the error must name)
    "no_action_scale": (lambda m: _without(m, "action.scale"), "action.scale"),
    "no_action_type": (lambda m: _without(m, "action.type"), "action.type"),
    "delta_from_current": (lambda m: _with(m, "action.type", "joint_pos_delta_from_current"), "action.type"),
    "scale_is_a_string": (lambda m: _with(m, "action.scale", "0.5"), "action.scale"),
    "no_policy_dt": (lambda m: _without(m, "policy_dt_s"), "policy_dt_s"),
    "no_start": (lambda m: _without(m, "start"), "start"),
    "unknown_posture": (lambda m: _with(m, "start.posture", "crouch"), "start.posture"),
    "stance_without_lift": (lambda m: _without(m, "start.lift_m"), "start.lift_m"),
    "stance_without_margin": (lambda m: _without(m, "start.margin_m"), "start.margin_m"),
}


def _npz_with_meta(tmp_path, robot, meta_text: str):
    good = tmp_path / "good.npz"
    _random_policy(robot).save(good)
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}
    p = tmp_path / "changed.npz"
    np.savez(p, **{**arrays, "meta": np.array(meta_text)})
    return p


def _onnx_with_meta(tmp_path, robot, meta_text: str):
    """Our ONNX export with its embedded metadata replaced by a side-car ``.json`` holding ``meta_text``."""
    import onnx
    from pedibench.learned.onnx_policy import export_onnx

    path = tmp_path / "p.onnx"
    export_onnx(_random_policy(robot), path)
    m = onnx.load(str(path))
    del m.metadata_props[:]
    onnx.save(m, str(path))
    (tmp_path / "p.onnx.json").write_text(meta_text)
    return path


def _load(fmt, tmp_path, robot, meta_text):
    if fmt == "npz":
        return NumpyPolicy.load(_npz_with_meta(tmp_path, robot, meta_text), robot.joint_names)
    pytest.importorskip("onnxruntime")
    from pedibench.learned.onnx_policy import OnnxPolicy

    return OnnxPolicy(_onnx_with_meta(tmp_path, robot, meta_text), robot)


@pytest.mark.parametrize("fmt", ["npz", "onnx"])
@pytest.mark.parametrize("case", sorted(META_ERRORS))
def test_bad_metadata_is_refused_at_load_naming_the_key(tmp_path, robot, fmt, case):
    change, key = META_ERRORS[case]
    meta = change(_random_policy(robot).meta.raw)
    with pytest.raises(PolicyFileError, match=f"'{key}'") as exc:
        _load(fmt, tmp_path, robot, json.dumps(meta))
    assert exc.value.key == key


@pytest.mark.parametrize("fmt", ["npz", "onnx"])
def test_metadata_that_is_not_a_json_object_is_a_policy_file_error(tmp_path, robot, fmt):
    with pytest.raises(PolicyFileError, match="expected an object"):
        _load(fmt, tmp_path, robot, json.dumps([1, 2, 3]))


@pytest.mark.parametrize("fmt", ["npz", "onnx"])
def test_valid_metadata_variants_still_load(tmp_path, robot, fmt):
    """The checks refuse only what the contract rules out: nominal start, no clip, no feed-forward load."""
    meta = _random_policy(robot).meta.raw
    meta = _with(_without(_without(meta, "action.clip"), "torque_ff_nm"), "start", {"posture": "nominal"})
    pol = _load(fmt, tmp_path, robot, json.dumps(meta))
    assert pol.meta.action_clip == np.inf and pol.meta.raw["start"]["posture"] == "nominal"


def test_shipped_policy_passes_the_checks(robot):
    from pedibench.learned.policy import DEFAULT_POLICY_PATH

    assert NumpyPolicy.load(DEFAULT_POLICY_PATH, robot.joint_names).meta.raw["action"]["type"] == (
        "joint_pos_offset_from_default"
    )


# ------------------------------------------------------------------ ONNX graph checks
def _graph_onnx(path, meta: dict, in_shape=("N", OBS_DIM), double=False, n_out=12, extra_input=False):
    """A linear ONNX policy ``obs @ W`` with the given input declaration (and optionally a second input h)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper
    from pedibench.learned.onnx_policy import META_KEY

    dtype, elem = (np.float64, TensorProto.DOUBLE) if double else (np.float32, TensorProto.FLOAT)
    W = np.random.default_rng(0).normal(0, 0.1, (OBS_DIM, n_out)).astype(dtype)
    inputs = [helper.make_tensor_value_info("obs", elem, list(in_shape))]
    nodes = [helper.make_node("MatMul", ["obs", "W"], ["y" if extra_input else "actions"])]
    if extra_input:  # a recurrent-style state input
        inputs.append(helper.make_tensor_value_info("h", elem, [1, n_out]))
        nodes.append(helper.make_node("Add", ["y", "h"], ["actions"]))
    graph = helper.make_graph(
        nodes, "g", inputs, [helper.make_tensor_value_info("actions", elem, None)], [numpy_helper.from_array(W, "W")]
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    helper.set_model_props(model, {META_KEY: json.dumps(meta)})
    onnx.save(model, str(path))
    return path, W


ONNX_GRAPH_ERRORS = {
    "mean_and_std_head": (dict(n_out=24), r"first output has shape \(1, 24\)"),
    "second_input": (dict(extra_input=True), r"2 inputs \['obs', 'h'\]"),
    "float64_input": (dict(double=True), r"tensor\(double\)"),
    "rank_3_input": (dict(in_shape=("N", 1, OBS_DIM)), "has shape"),
    "fixed_batch_of_64": (dict(in_shape=(64, OBS_DIM)), "has shape"),
}


@pytest.mark.parametrize("case", sorted(ONNX_GRAPH_ERRORS))
def test_onnx_graph_outside_the_contract_is_refused_at_load(tmp_path, robot, case):
    pytest.importorskip("onnxruntime")
    from pedibench.learned.onnx_policy import OnnxPolicy

    kwargs, message = ONNX_GRAPH_ERRORS[case]
    path, _ = _graph_onnx(tmp_path / "g.onnx", _random_policy(robot).meta.raw, **kwargs)
    with pytest.raises(PolicyFileError, match=message):
        OnnxPolicy(path, robot)


def test_onnx_output_not_finite_on_zero_observation_is_refused(tmp_path, robot):
    pytest.importorskip("onnxruntime")
    from pedibench.learned.onnx_policy import OnnxPolicy, export_onnx

    pol = _random_policy(robot)
    pol.obs_std[5] = -pol.eps  # normaliser denominator 0 -> 0/0 = NaN for a zero observation
    path = tmp_path / "nan.onnx"
    export_onnx(pol, path)
    with pytest.raises(PolicyFileError, match="not finite"):
        OnnxPolicy(path, robot)


@pytest.mark.parametrize("in_shape", [("batch", "num_obs"), (None, OBS_DIM), (1, OBS_DIM)])
def test_onnx_accepts_any_symbolic_or_unit_batch_dimension(tmp_path, robot, in_shape):
    pytest.importorskip("onnxruntime")
    from pedibench.learned.onnx_policy import OnnxPolicy

    path, W = _graph_onnx(tmp_path / "g.onnx", _random_policy(robot).meta.raw, in_shape=in_shape)
    o = np.random.default_rng(8).normal(size=OBS_DIM)
    np.testing.assert_allclose(OnnxPolicy(path, robot)(o), o @ W, atol=1e-4)  # same joint order: no remap


# ------------------------------------------------------------------ non-finite values in the controller
class _ScriptedPolicy:
    """Returns the given actions in turn and records the observations it was called with."""

    def __init__(self, actions):
        self.actions = list(actions)
        self.seen = []

    def __call__(self, obs):
        self.seen.append(np.array(obs))
        return self.actions.pop(0)


def test_controller_holds_the_last_finite_action_on_nan_or_inf(robot):
    from pedibench.learned.controller import PolicyController
    from pedibench.learned.policy import PolicyMeta

    meta = PolicyMeta(_with(_random_policy(robot).meta.raw, "start", {"posture": "nominal"}))
    nan, inf = np.full(12, np.nan), np.r_[np.inf, np.zeros(11)]
    a1 = np.linspace(-0.5, 0.5, 12)
    pol = _ScriptedPolicy([nan, a1, inf, nan, a1 * 2])
    ctrl = PolicyController(pol, meta, "scripted", robot)
    target = np.array([0.4, -0.2, 0.3])
    ctrl.reset(robot, standing_state(robot))
    q_of = [meta.default_joint_pos_rad + meta.action_scale * a for a in (np.zeros(12), a1, a1 * 2)]

    cmds = [ctrl.compute(standing_state(robot, time_s=0.02 * k), target) for k in range(4)]
    # NaN before any finite action: the zero action (default pose); then a1; inf (clip would hide it) and NaN hold a1
    for cmd, q, bad in zip(cmds, [q_of[0], q_of[1], q_of[1], q_of[1]], [True, False, True, True], strict=True):
        np.testing.assert_allclose(cmd.joint_pos_target_rad, q, atol=1e-12)
        assert cmd.info["nonfinite"] is bad  # the episode runner counts values that are True
        assert cmd.info.get("nonfinite_in") == ("action" if bad else None)
    np.testing.assert_allclose(cmds[0].torque_ff_nm, meta.torque_ff_nm)

    # A NaN observation (e.g. a joint velocity) is not given to the policy at all, and names the block.
    n_calls = len(pol.seen)
    vel = np.zeros(12)
    vel[4] = np.nan
    cmd = ctrl.compute(standing_state(robot, time_s=0.1, joint_vel_rad_s=vel), target)
    assert len(pol.seen) == n_calls and cmd.info["nonfinite"] is True and "joint_vel" in cmd.info["nonfinite_in"]
    np.testing.assert_allclose(cmd.joint_pos_target_rad, q_of[1], atol=1e-12)

    # The next finite call sees the held action as its last_action and runs normally.
    cmd = ctrl.compute(standing_state(robot, time_s=0.12), target)
    np.testing.assert_allclose(pol.seen[-1][obs_slices(12)["last_action"]], a1)
    np.testing.assert_allclose(cmd.joint_pos_target_rad, q_of[2], atol=1e-12)
    assert cmd.info["nonfinite"] is False


def test_the_policy_format_module_imports_no_controller_or_export_code():
    """policy.py is what the controllers import; the export (which imports them) lives elsewhere."""
    import subprocess
    import sys

    code = (
        "import sys, pedibench.learned.policy; "
        "print(sorted(m for m in sys.modules if m.startswith('pedibench.learned.')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "['pedibench.learned.observations', 'pedibench.learned.policy']"


def test_the_documented_export_command_line_parses(capsys):
    """learned/README.md runs ``python -m pedibench.learned.export_policy CHECKPOINT``."""
    import runpy
    import sys

    old = sys.argv
    sys.argv = ["export_policy", "--help"]
    try:
        with pytest.raises(SystemExit) as e:
            runpy.run_module("pedibench.learned.export_policy", run_name="__main__")
    finally:
        sys.argv = old
    assert e.value.code == 0 and "checkpoint" in capsys.readouterr().out
