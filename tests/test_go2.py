"""Unitree Go2, the second robot: model agreement, standing, scaled experiments, controllers on it."""

import subprocess
import sys
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from pedibench.control.protocol import make_controller
from pedibench.core.errors import PolicyFileError, UnknownNameError
from pedibench.harness.episode import EpisodeSpec, run_episode
from pedibench.harness.experiment import load_experiment
from pedibench.harness.metrics import final_error
from pedibench.robots.model import load_robot
from pedibench.robots.spec import ANYMAL_C, GO2, get_robot_spec
from pedibench.sim.world import Simulator, WorldConfig


@pytest.fixture(scope="module")
def robot():
    return load_robot("go2")


@pytest.fixture(scope="module")
def sim():
    return Simulator(WorldConfig(robot="go2"))


def _urdf_mass_kg(path) -> float:
    """Sum of every <inertial><mass> of the URDF, read as XML (independent of Pinocchio)."""
    root = ET.parse(path).getroot()
    return sum(float(m.get("value")) for m in root.iter("mass"))


def test_registered():
    assert get_robot_spec("go2") is GO2
    with pytest.raises(UnknownNameError):
        get_robot_spec("go3")


def test_mass_matches_urdf(sim, robot):
    urdf = _urdf_mass_kg(robot.urdf_path)
    assert robot.total_mass_kg == pytest.approx(urdf, rel=0.01)
    assert float(sim.model.body_mass[1:].sum()) == pytest.approx(urdf, rel=0.01)
    assert float(sim.model.body_mass[1:].sum()) == pytest.approx(robot.total_mass_kg, abs=1e-9)


def test_foot_frames_agree(sim, robot):
    rng = np.random.default_rng(3)
    data = robot.pin_model.createData()
    lo, hi = robot.joint_lower_rad, robot.joint_upper_rad
    for _ in range(20):
        pos, quat = rng.uniform(-1, 1, 3), rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        q = rng.uniform(lo, hi)
        sim.data.qpos[:3], sim.data.qpos[3:7], sim.data.qpos[7 : sim.nq_robot] = pos, quat, q
        mujoco.mj_forward(sim.model, sim.data)
        p_pin = robot.foot_positions(robot.pin_q(pos, quat, q), data)
        np.testing.assert_allclose(sim.data.site_xpos[sim.foot_sites], p_pin, atol=1e-5, rtol=0)


def test_joint_order_and_limits(sim, robot):
    spec = robot.spec
    assert spec.n_joints == 12 and spec.nq == sim.model.nq and spec.nv == sim.model.nv
    assert [sim.model.joint(i + 1).name for i in range(spec.n_joints)] == list(spec.joint_names)
    assert [robot.pin_model.names[int(j)] for j in robot.pin_joint_ids] == list(spec.joint_names)
    q = np.arange(12.0)
    assert np.array_equal(robot.joints_from_pin_q(robot.pin_q([0, 0, 0], [1, 0, 0, 0], q)), q)
    # the URDF's limits: hip and thigh 23.7 N m, calf 45.43 N m
    np.testing.assert_allclose(robot.effort_limit_nm, [23.7, 23.7, 45.43] * 4, atol=1e-9)
    for i, name in enumerate(spec.joint_names):
        np.testing.assert_allclose(sim.model.joint(name).range, [robot.joint_lower_rad[i], robot.joint_upper_rad[i]])
    assert spec.knee_joint("FR") == "FR_calf_joint" and spec.hip_flexion_joint("FR") == "FR_thigh_joint"
    assert spec.swing_leg == "FR" and spec.stance_legs == ("FL", "RL", "RR")


def test_collision_geometry(sim, robot):
    """Every URDF collision mesh is a MuJoCo mesh geom, but the feet, which are spheres at the foot frames."""
    m = sim.model
    n_meshes = sum(1 for go in robot.pin_collision.geometryObjects if go.meshPath)
    feet = [g for g in range(m.ngeom) if 0 <= sim.geom_category[g] < 10]
    mesh_geoms = [g for g in range(m.ngeom) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
    assert len(feet) == 4 and len(mesh_geoms) == n_meshes - 4
    mujoco.mj_resetData(m, sim.data)
    mujoco.mj_forward(m, sim.data)
    for leg, g in enumerate(feet):
        assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE and m.geom_size[g, 0] == GO2.foot_sphere_radius_m
        np.testing.assert_allclose(sim.data.geom_xpos[g], sim.data.site_xpos[sim.foot_sites[leg]], atol=1e-12)
    base = [g for g in range(m.ngeom) if sim.geom_category[g] == 10]
    assert len(base) == 1  # the base mesh: its ground contact is a fall


def test_foot_sphere_fits_the_mesh(robot):
    """The 23 mm sphere's bottom is where the shipped foot mesh's lowest point is (within 1 mm)."""
    go = next(g for g in robot.pin_collision.geometryObjects if g.name == "FR_foot_0")
    s = mujoco.MjSpec()
    s.add_mesh(name="foot", file=go.meshPath)
    s.worldbody.add_body().add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="foot")
    m = s.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    v = m.mesh_vert[: m.mesh_vertnum[0]] @ d.geom_xmat[0].reshape(3, 3).T + d.geom_xpos[0]  # in the foot frame
    assert -v[:, 2].min() == pytest.approx(GO2.foot_sphere_radius_m, abs=1e-3)
    assert np.linalg.norm(v, axis=1).max() < GO2.foot_sphere_radius_m + 0.005


def test_scales_match_the_models(robot):
    anymal = load_robot("anymal_c")
    assert ANYMAL_C.length_scale == 1.0 and ANYMAL_C.mass_scale == 1.0
    assert GO2.length_scale == pytest.approx(robot.nominal_base_height_m / anymal.nominal_base_height_m, rel=0.02)
    assert GO2.mass_scale == pytest.approx(robot.total_mass_kg / anymal.total_mass_kg, rel=0.01)


def test_stand_holds_the_nominal_pose(sim, robot):
    """kp 60 / kd 1.5 plus the static feed-forward hold the SRDF pose: base within 1 cm, joints within 0.02 rad."""
    ctrl = make_controller("stand", robot)
    rec = run_episode(sim, ctrl, EpisodeSpec(world=WorldConfig(robot="go2"), duration_s=3.0))
    state = sim.state()  # the episode's last instant
    heights = rec.base_pos_world[:, 2]
    assert not rec.fallen and rec.t_s[-1] == pytest.approx(3.0)
    assert abs(heights[-1] - robot.nominal_base_height_m) < 0.01
    assert np.ptp(heights[rec.t_s >= 1.0]) < 0.002  # at rest after the drop
    assert np.abs(state.joint_pos_rad - robot.nominal_joint_pos_rad).max() < 0.02
    assert state.foot_contact.all() and sim.contacts()[2] == 0  # on its feet, no other link on the ground
    assert np.all(np.abs(state.joint_torque_nm) < 0.5 * robot.effort_limit_nm)


def test_experiments_scaled_to_go2():
    a, g = load_experiment("close_range_tracking"), load_experiment("close_range_tracking", robot="go2")
    assert g.robot == "go2" and a.robot == "anymal_c"
    np.testing.assert_allclose(g.targets.low, np.array(a.targets.low) * GO2.length_scale, atol=1e-15)
    np.testing.assert_allclose(g.targets.high, np.array(a.targets.high) * GO2.length_scale, atol=1e-15)
    a, g = load_experiment("base_disturbance", quick=True), load_experiment("base_disturbance", True, "go2")
    fa = [sc.base_force_n[0] for sc in a.scenarios]
    fg = [sc.base_force_n[0] for sc in g.scenarios]
    np.testing.assert_allclose(fg, np.array(fa) * GO2.mass_scale, atol=1e-12)
    p = load_experiment("payload", robot="go2")
    assert max(sc.payload_kg for sc in p.scenarios) == pytest.approx(3.0 * GO2.mass_scale)
    with pytest.raises(UnknownNameError):
        load_experiment("payload", robot="go3")


def test_scene_scaled_to_go2():
    a = load_experiment("door_push", quick=True).scene.sample(0, 0)
    g = load_experiment("door_push", quick=True, robot="go2").scene.sample(0, 0)
    L, M = GO2.length_scale, GO2.mass_scale
    assert g.x_m == pytest.approx(a.x_m * L) and g.y_m == pytest.approx(a.y_m * L)
    assert g.p("handle_height_m") == pytest.approx(a.p("handle_height_m") * L)
    assert g.p("hinge_stiffness_nm_rad") == pytest.approx(a.p("hinge_stiffness_nm_rad") * M * L)
    assert g.p("latch_deg") == a.p("latch_deg")
    Simulator(WorldConfig(robot="go2", scene=g))  # the scaled scene builds


def test_learned_policy_refuses_go2(robot):
    with pytest.raises(PolicyFileError, match="joint"):
        make_controller("learned", robot)


# A close-range target at the centre of the scaled box, on flat ground. Tolerances: wbc_qp (and mpc_wbc,
# which stands like it for close targets) are held to the 0.02 m; the PD-driven IK controllers
# to 0.05 m (their sag under load, ~1 cm measured at Go2's kp 60).
CLOSE_TOL_M = {"wbc_qp": 0.02, "mpc_wbc": 0.02, "fixed_base_ik": 0.05, "placo_wbik": 0.05}


@pytest.mark.parametrize("name", sorted(CLOSE_TOL_M))
def test_close_range_episode(name, sim, robot):
    exp = load_experiment("close_range_tracking", robot="go2")
    target = (np.array(exp.targets.low) + np.array(exp.targets.high)) / 2
    ctrl = make_controller(name, robot)
    spec = EpisodeSpec(world=sim.cfg, duration_s=4.0, targets=((0.0, tuple(target)),), settle_s=1.0)
    rec = run_episode(sim, ctrl, spec)
    assert not rec.fallen
    assert final_error(rec.error_m, rec.t_s, 0.2) < CLOSE_TOL_M[name]


def test_cli_export_model_go2(tmp_path):
    out = tmp_path / "go2.xml"
    r = subprocess.run(
        [sys.executable, "-m", "pedibench.cli", "export-model", "--robot", "go2", "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.nu == 24 and m.body("base").id == 1
    r = subprocess.run(
        [sys.executable, "-m", "pedibench.cli", "run", "stand_still", "--robot", "go3", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "go3" in r.stderr


def test_anymal_experiments_are_the_files_numbers():
    """Scale 1.0 is exact: ANYmal C's targets and forces are the TOML's floats, bit for bit."""
    import tomllib

    from pedibench.harness.experiment import EXPERIMENTS_DIR

    raw = tomllib.loads((EXPERIMENTS_DIR / "close_range_tracking.toml").read_text())
    t = load_experiment("close_range_tracking", robot="anymal_c").targets
    assert t.low == tuple(raw["targets"]["low"]) and t.high == tuple(raw["targets"]["high"])
    b = load_experiment("base_disturbance", robot="anymal_c")
    raw = tomllib.loads((EXPERIMENTS_DIR / "base_disturbance.toml").read_text())
    assert sorted({sc.base_force_n[0] for sc in b.scenarios if sc.base_force_n[0] > 0}) == [
        float(m) for m in raw["sweep"]["magnitudes_n"] if m > 0
    ]


def test_fixed_base_ik_joint_path_per_robot():
    """auto keeps the original per-joint limiter on ANYmal C; on Go2 it scrapes the ground, a straight one does not."""
    from pedibench.baselines.fixed_base_ik import close_range_box_control, swing_path_floor_margin

    assert make_controller("fixed_base_ik", load_robot("anymal_c")).joint_path == "per_joint"
    ctrl = make_controller("fixed_base_ik", load_robot("go2"))
    assert ctrl.joint_path == "straight"
    lo, hi = close_range_box_control("go2")
    targets = np.random.default_rng(0).uniform(lo, hi, (100, 3))
    assert swing_path_floor_margin(ctrl, targets, "per_joint").min() < -0.01  # 1 cm and more into the ground
    assert swing_path_floor_margin(ctrl, targets, "straight").min() > 0.01


def test_definition_names_the_robot():
    """A run on another robot than the file's records it (provenance, export) and never resumes the other's table."""
    assert load_experiment("stand_still", robot="go2").raw["robot"] == "go2"
    assert "robot" not in load_experiment("stand_still").raw
    assert load_experiment("stand_still", robot="anymal_c").raw == load_experiment("stand_still").raw
