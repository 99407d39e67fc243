"""``onnx:PATH``: run an ONNX policy (ours or trained elsewhere) as a pedibench controller.

The contract is docs/policy_contract.md. The policy metadata (the same JSON
as in our ``.npz``) is read from the ONNX model's ``metadata_props`` key
``pedibench_policy``, or else from a side-car file ``PATH.json``. Two things
may differ from pedibench's own conventions and are converted here, by name:

- ``joint_names``: any permutation of the robot's joints (Isaac Lab orders
  ANYmal's joints type-major: all HAA, then all HFE, then all KFE). The joint
  blocks of the observation are permuted into the policy's order and the
  actions back.
- ``obs_scales``: per-block scales; blocks are rescaled from ours to theirs.

The observation layout (block order and sizes), frames and the action formula
must be as in the contract. The metadata is checked by ``validate_meta`` (as for
``.npz``), the graph at load by its declared input and one inference on a zero
observation. onnxruntime is optional (``pedibench[onnx]``).
``export_onnx`` writes our numpy policy as ONNX with the ``onnx`` package
(Sub, Div, Gemm, Elu; no torch needed).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pedibench.core.errors import PolicyFileError
from pedibench.robots.model import RobotModel

from .controller import PolicyController, file_fingerprint
from .observations import OBS_SCALES, obs_dim, obs_slices
from .policy import NumpyPolicy, PolicyMeta, validate_meta

META_KEY = "pedibench_policy"
JOINT_BLOCKS = ("joint_pos_rel", "joint_vel", "last_action")


def export_onnx(policy: NumpyPolicy, path: str | Path, opset: int = 17) -> None:
    """Write ``policy`` as ONNX: input ``obs`` (N, n_obs) float32 -> output ``actions`` (N, n_joints)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    inits = [
        numpy_helper.from_array(policy.obs_mean.astype(np.float32), "obs_mean"),
        numpy_helper.from_array((policy.obs_std + policy.eps).astype(np.float32), "obs_den"),
    ]
    nodes = [helper.make_node("Sub", ["obs", "obs_mean"], ["x_c"]), helper.make_node("Div", ["x_c", "obs_den"], ["h0"])]
    cur = "h0"
    for k, (W, b) in enumerate(policy.weights):
        inits += [
            numpy_helper.from_array(W.astype(np.float32), f"W{k}"),
            numpy_helper.from_array(b.astype(np.float32), f"b{k}"),
        ]
        last = k == len(policy.weights) - 1
        out = "actions" if last else f"z{k}"
        nodes.append(helper.make_node("Gemm", [cur, f"W{k}", f"b{k}"], [out], transB=1))
        if not last:
            nodes.append(helper.make_node("Elu", [out], [f"h{k + 1}"], alpha=1.0))
            cur = f"h{k + 1}"
    n_out = policy.weights[-1][0].shape[0]
    graph = helper.make_graph(
        nodes,
        "pedibench_policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["N", policy.weights[0][0].shape[1]])],
        [helper.make_tensor_value_info("actions", TensorProto.FLOAT, ["N", n_out])],
        initializer=inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)], producer_name="pedibench")
    model.ir_version = 8
    helper.set_model_props(model, {META_KEY: json.dumps(policy.meta.raw)})
    onnx.checker.check_model(model)
    onnx.save(model, str(path))


class OnnxPolicy:
    """onnxruntime session on (n_obs,) observations in pedibench order; converts joint order and scales."""

    def __init__(self, path: str | Path, robot: RobotModel):
        try:
            import onnxruntime as ort
        except ImportError:
            raise PolicyFileError(str(path), "onnxruntime is not installed: pip install 'pedibench[onnx]'") from None
        path = Path(path)
        if not path.exists():
            raise PolicyFileError(str(path), "no such ONNX file")
        try:
            self.session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own exception types
            raise PolicyFileError(str(path), f"onnxruntime cannot load it ({e})") from None
        props = self.session.get_modelmeta().custom_metadata_map
        if META_KEY in props:
            raw = props[META_KEY]
        elif path.with_suffix(path.suffix + ".json").exists():
            raw = path.with_suffix(path.suffix + ".json").read_text()
        else:
            raise PolicyFileError(
                str(path),
                f"no policy metadata: add metadata_props[{META_KEY!r}] or {path.name}.json (docs/policy_contract.md)",
            )
        try:
            meta = json.loads(raw)
        except json.JSONDecodeError as e:
            raise PolicyFileError(str(path), f"corrupt policy metadata ({e})") from None
        validate_meta(meta, str(path))
        names = list(meta["joint_names"])
        robot_names = list(robot.joint_names)
        if sorted(names) != sorted(robot_names):
            raise PolicyFileError(str(path), f"joint names {names} are not a permutation of the robot's {robot_names}")
        self.n_obs = obs_dim(len(names))
        self.input_name = self._check_graph(str(path), len(names))
        # perm[i] = robot index of the policy's joint i
        self.perm = np.array([robot_names.index(n) for n in names])
        self.inv = np.argsort(self.perm)
        sl = obs_slices(len(names))
        self.obs_index = np.arange(self.n_obs)
        for blk in JOINT_BLOCKS:
            self.obs_index[sl[blk]] = sl[blk].start + self.perm
        self.obs_gain = np.ones(self.n_obs)
        theirs = meta.get("obs_scales", OBS_SCALES)
        for blk, s in OBS_SCALES.items():
            self.obs_gain[sl[blk]] = float(theirs.get(blk, s)) / s
        # Meta in robot order for the controller.
        robot_meta = dict(meta)
        robot_meta["joint_names"] = robot_names
        for key in ("default_joint_pos_rad", "torque_ff_nm"):
            if key in meta:
                robot_meta[key] = np.asarray(meta[key], float)[self.inv].tolist()
        self.meta = PolicyMeta(robot_meta)

    def _check_graph(self, where: str, n_act: int) -> str:
        """The contract's graph: one float32 input (batch, n_obs); first output (1, n_act), finite on zeros.

        Returns the input name. Shapes are read from the graph where they are
        fixed (a symbolic batch dimension may have any name) and then checked
        by one dummy inference, which also catches what the declared shapes
        leave open (e.g. a 24-wide mean + std head behind a symbolic width).
        """
        n_obs = self.n_obs
        inputs = self.session.get_inputs()
        if len(inputs) != 1:
            raise PolicyFileError(
                where,
                f"{len(inputs)} inputs {[i.name for i in inputs]}; the contract has one, obs (N, {n_obs}) "
                "(recurrent policies with state inputs are not supported)",
            )
        inp = inputs[0]
        shape = list(inp.shape or [])

        def fits(dim, n: int) -> bool:  # a symbolic dimension (any name, or None) fits any size
            return dim == n if isinstance(dim, int) else True

        if len(shape) != 2 or not (fits(shape[0], 1) and fits(shape[1], n_obs)):
            raise PolicyFileError(where, f"input {inp.name!r} has shape {shape}, expected (N, {n_obs}) or (1, {n_obs})")
        if inp.type != "tensor(float)":
            raise PolicyFileError(where, f"input {inp.name!r} is {inp.type}, expected tensor(float) (float32)")
        try:
            y = self.session.run(None, {inp.name: np.zeros((1, n_obs), np.float32)})[0]
        except Exception as e:  # onnxruntime raises its own exception types
            raise PolicyFileError(where, f"inference on a zero observation (1, {n_obs}) failed ({e})") from None
        if np.shape(y) != (1, n_act):
            raise PolicyFileError(
                where,
                f"first output has shape {np.shape(y)} for a (1, {n_obs}) input, expected (1, {n_act}): "
                "the action (Gaussian mean) only",
            )
        if not np.all(np.isfinite(np.asarray(y, float))):
            raise PolicyFileError(where, f"first output on a zero observation is not finite: {np.ravel(y)}")
        return inp.name

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = (np.asarray(obs, float)[self.obs_index] * self.obs_gain).astype(np.float32)[None]
        y = self.session.run(None, {self.input_name: x})[0][0]
        return np.asarray(y, float)[self.inv]


def make_onnx(robot: RobotModel, arg: str | None = None) -> PolicyController:
    """Controller ``onnx:PATH``."""
    if not arg:
        raise PolicyFileError("onnx", "give the file: onnx:PATH")
    pol = OnnxPolicy(arg, robot)
    return PolicyController(pol, pol.meta, f"onnx:{arg}", robot, file_fingerprint(arg))


make_onnx.requires_arg = True  # type: ignore[attr-defined]  # nothing to run without a path (reproduce skips it)
