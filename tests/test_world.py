import math

import mujoco
import numpy as np
import pytest

from pedibench.control.stand import make_stand
from pedibench.core.errors import TimingError
from pedibench.harness.episode import EpisodeSpec, episode_metrics, run_episode
from pedibench.sim.world import (
    ForceDisturbance,
    Simulator,
    TerrainConfig,
    TwistPushes,
    WorldConfig,
    steps_per_period,
    terrain_heights,
)

STANCE = (0, 2, 3)


def test_timing_must_divide():
    assert steps_per_period(0.0025, 0.02) == 8
    assert steps_per_period(0.005, 0.02) == 4
    with pytest.raises(TimingError, match="whole multiple"):
        steps_per_period(0.0025, 0.021)
    with pytest.raises(TimingError):
        steps_per_period(0.003, 0.02)


@pytest.mark.parametrize("terrain", ["flat", "rough"])
def test_stand_holds_for_10_s(terrain):
    spec = EpisodeSpec(world=WorldConfig(terrain=TerrainConfig(kind=terrain)), duration_s=10.0, settle_s=1.0)
    sim = Simulator(spec.world)
    rec = run_episode(sim, make_stand(sim.robot), spec)
    m = episode_metrics(rec, spec, STANCE)
    assert not m["fallen"]
    assert m["base_height_change_m"] < 0.01
    assert m["stance_foot_slip_m"] < 0.01
    assert rec.foot_contact[-1].all()


def test_rough_terrain_heights_and_seed():
    t = TerrainConfig(kind="rough", seed=3)
    h = terrain_heights(t)
    assert h.shape == (41, 41)
    assert h.min() >= -0.08 and h.max() <= 0.08 and h.std() > 0.03
    assert not np.allclose(h, terrain_heights(TerrainConfig(kind="rough", seed=4)))
    sim = Simulator(WorldConfig(terrain=t))
    # The model's height field reproduces the heights at grid nodes (to float32 precision).
    x, y = -4.0 + 0.2 * 7, -4.0 + 0.2 * 11
    assert sim.ground_height(x, y) == pytest.approx(h[11, 7], abs=1e-6)  # float32 height field
    hf = sim.model.hfield_data.reshape(41, 41) * sim.model.hfield_size[0, 2] + sim.model.geom("ground").pos[2]
    np.testing.assert_allclose(hf, h, atol=1e-6)


@pytest.mark.parametrize("seed", range(6))
def test_rough_reset_puts_no_foot_into_the_ground(seed):
    """Spawn heights come from ray casts on the triangulated field (a grid interpolation sank feet 2.5 cm)."""
    sim = Simulator(WorldConfig(terrain=TerrainConfig(kind="rough", seed=seed)))
    sim.reset()
    mujoco.mj_forward(sim.model, sim.data)
    depths = [c.dist for c in sim.data.contact[: sim.data.ncon]]
    assert min(depths, default=0.0) > -1e-3


def test_state_fields_describe_one_instant():
    """After mj_step, MuJoCo's xmat/site_xpos are pre-step; the state must match its own qpos."""
    sim = Simulator(WorldConfig())
    sim.reset()
    ctrl = make_stand(sim.robot)
    ctrl.reset(sim.robot, sim.state())
    sim.apply(ctrl.compute(sim.state(), np.zeros(3)))
    sim.data.qvel[6:] = 3.0  # fast joints: a one-step lag would show as millimetres
    sim.step()
    st = sim.state()
    r = sim.robot
    feet = r.foot_positions(r.pin_q(st.base_pos_world, st.base_quat_wxyz, st.joint_pos_rad))
    np.testing.assert_allclose(st.foot_pos_world, feet, atol=1e-9)
    from pedibench.core.state import quat_to_rotation

    np.testing.assert_allclose(st.rotation_base_to_world, quat_to_rotation(st.base_quat_wxyz), atol=1e-12)


def test_state_owns_its_arrays_and_matches_the_simulation_buffers():
    """The state is read through views cached at build time: each field equals MuJoCo's buffer at that
    instant, and none of them changes when the simulation steps on (nor after a reset)."""
    sim = Simulator(WorldConfig())
    for _ in range(2):  # the cached views must survive mj_resetData
        sim.reset()
        ctrl = make_stand(sim.robot)
        ctrl.reset(sim.robot, sim.state())
        sim.apply(ctrl.compute(sim.state(), np.zeros(3)))
        sim.step(40)
        st = sim.state()
        d, nq, nv = sim.data, sim.nq_robot, sim.nv_robot
        np.testing.assert_array_equal(np.r_[st.base_pos_world, st.base_quat_wxyz, st.joint_pos_rad], d.qpos[:nq])
        np.testing.assert_array_equal(np.r_[st.base_linvel_world, st.base_angvel_base, st.joint_vel_rad_s], d.qvel[:nv])
        np.testing.assert_array_equal(st.joint_torque_nm, d.qfrc_actuator[6:nv])
        np.testing.assert_array_equal(st.foot_pos_world, d.site_xpos[sim.foot_sites])
        np.testing.assert_array_equal(st.base_rotation, d.xmat[sim.base_body].reshape(3, 3))
        np.testing.assert_array_equal(d.ctrl[sim.pd_ids], ctrl.compute(st, np.zeros(3)).joint_pos_target_rad)
        frozen = {f: np.copy(getattr(st, f)) for f in ("base_pos_world", "joint_torque_nm", "foot_pos_world")}
        frozen["base_rotation"] = st.base_rotation.copy()
        frozen["foot_contact"] = st.foot_contact.copy()
        d.qvel[6:nv] = 2.0
        sim.step(8)
        sim.state()
        for f, v in frozen.items():
            np.testing.assert_array_equal(getattr(st, f), v, err_msg=f)
        assert not np.array_equal(sim.state().joint_torque_nm, st.joint_torque_nm)


def test_index_lists_become_slices_only_when_consecutive():
    from pedibench.sim.world import as_slice

    assert as_slice(np.array([1, 2, 3, 4])) == slice(1, 5)
    gaps = as_slice(np.array([1, 3, 4]))
    assert isinstance(gaps, np.ndarray) and gaps.tolist() == [1, 3, 4]
    assert isinstance(as_slice(np.array([4, 3])), np.ndarray)
    x = np.arange(10.0)
    for ids in ([1, 2, 3, 4], [1, 3, 4], [4, 3]):
        np.testing.assert_array_equal(x[as_slice(np.array(ids))], x[ids])


def test_friction_and_payload_reach_the_model():
    sim = Simulator(WorldConfig(friction=0.1, payload_kg=2.0))
    g = sim.model.geom("ground")
    assert g.friction[0] == pytest.approx(0.1)
    assert g.priority[0] == 1  # the ground's friction wins over the robot's
    assert float(sim.model.body_mass[1:].sum()) == pytest.approx(sim.robot.total_mass_kg + 2.0)
    assert sim.model.body("payload").parentid[0] == sim.model.body("RF_KFE_link").id


def test_base_force_pushes_along_its_direction():
    spec = EpisodeSpec(
        duration_s=2.0, disturbances=(ForceDisturbance("base", (150.0, 0, 0), start_s=0.5),), settle_s=0.4
    )
    sim = Simulator(spec.world, spec.disturbances)
    rec = run_episode(sim, make_stand(sim.robot), spec)
    dx = rec.base_pos_world[-1, 0] - rec.base_pos_world[0, 0]
    assert dx > 0.01 and abs(rec.base_pos_world[-1, 1] - rec.base_pos_world[0, 1]) < 0.5 * dx


def test_foot_force_applies_at_the_foot_point():
    f = np.array([0.0, 0.0, -30.0])
    sim = Simulator(WorldConfig(), (ForceDisturbance("RF", tuple(f)),))
    sim.reset()
    sim._apply_disturbances(0.0)
    b = sim.foot_bodies[1]
    wrench = sim.data.xfrc_applied[b]
    np.testing.assert_allclose(wrench[:3], f)
    lever = sim.data.site_xpos[sim.foot_sites[1]] - sim.data.xipos[b]
    np.testing.assert_allclose(wrench[3:], np.cross(lever, f), atol=1e-12)


def test_force_profiles():
    d = ForceDisturbance("base", (1, 0, 0), start_s=1.0, duration_s=2.0, profile="half_sine")
    assert d.scale(0.5) == 0 and d.scale(2.0) == pytest.approx(1.0) and d.scale(3.5) == 0
    r = ForceDisturbance("base", (1, 0, 0), start_s=0.0, duration_s=2.0, profile="ramp")
    assert r.scale(1.0) == pytest.approx(0.5)
    assert ForceDisturbance("base", (1, 0, 0)).scale(1e6) == 1.0 and math.isinf(
        ForceDisturbance("base", (1, 0, 0)).duration_s
    )


def _trajectory(seed):
    spec = EpisodeSpec(
        world=WorldConfig(terrain=TerrainConfig(kind="rough")),
        duration_s=3.5,
        disturbances=(TwistPushes(interval_s=1.0, seed=0),),
        seed=seed,
    )
    sim = Simulator(spec.world, spec.disturbances)
    return run_episode(sim, make_stand(sim.robot), spec).base_pos_world


def test_determinism_under_a_seed():
    a, b, c = _trajectory(5), _trajectory(5), _trajectory(6)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_twist_push_sets_base_velocity():
    sim = Simulator(WorldConfig(), (TwistPushes(interval_s=0.1, max_lin_m_s=0.6, max_ang_rad_s=0.6),))
    sim.reset(seed=1)
    sim.data.time = 0.1
    sim._apply_disturbances(0.1)
    v = sim.data.qvel[:3].copy()
    assert np.all(np.abs(v) <= 0.6) and np.linalg.norm(v) > 0.05


def test_fall_flag_on_base_contact():
    sim = Simulator(WorldConfig())
    sim.reset()
    sim.data.qpos[2] = 0.05  # base on the ground
    mujoco.mj_forward(sim.model, sim.data)
    sim._contacts_time = -1.0
    assert sim.fallen()
    sim.reset()
    assert not sim.fallen()


def test_torque_only_command_switches_pd_off():
    from pedibench.core.state import JointCommand

    sim = Simulator(WorldConfig())
    sim.reset()
    sim.apply(JointCommand(torque_ff_nm=np.full(12, 5.0)))
    sim.step(1)
    np.testing.assert_allclose(sim.data.qfrc_actuator[6:], 5.0, atol=1e-9)
    sim.apply(JointCommand(torque_ff_nm=np.full(12, 500.0)))
    sim.step(1)
    np.testing.assert_allclose(sim.data.qfrc_actuator[6:], 80.0, atol=1e-9)  # clipped to the effort limit


def test_ground_height_off_the_terrain_patch_is_an_error():
    from pedibench.core.errors import PedibenchError

    sim = Simulator(WorldConfig(terrain=TerrainConfig(kind="rough", size_m=8.0)))
    assert np.isfinite(sim.ground_height(3.9, 0.0))
    with pytest.raises(PedibenchError, match="no ground under"):
        sim.ground_height(4.5, 0.0)
