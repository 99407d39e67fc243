"""The drive model: torque-speed envelope, velocity limit enforced, command delay exact, joint friction."""

import mujoco
import numpy as np
import pytest

from pedibench.core.state import JointCommand
from pedibench.fidelity.actuation import CommandDelay, Drive, torque_limits
from pedibench.fidelity.plant import make_plant
from pedibench.fidelity.profile import ActuationConfig, Profile, load_profile
from pedibench.sim.world import Simulator, WorldConfig

EFFORT = np.full(3, 80.0)


def test_torque_speed_envelope():
    lo, hi = torque_limits(np.array([0.0, 2.5, 5.0]), EFFORT, 7.5, 2.5)
    assert np.allclose(hi, [80, 80, 40]) and np.allclose(lo, [-80, -80, -80])
    lo, hi = torque_limits(np.array([7.5, 10.0, 20.0]), EFFORT, 7.5, 2.5)
    assert np.allclose(hi, [0, -40, -80])  # past the limit the drive can only brake
    assert np.allclose(lo, [-80, -80, -80])
    lo, hi = torque_limits(-np.array([5.0, 7.5, 10.0]), EFFORT, 7.5, 2.5)
    assert np.allclose(lo, [-40, 0, 40]) and np.allclose(hi, [80, 80, 80])  # symmetric


def test_command_delay_releases_after_exactly_its_steps():
    a, b = JointCommand(torque_ff_nm=np.ones(2)), JointCommand(torque_ff_nm=2 * np.ones(2))
    d = CommandDelay(3, a)
    d.push(10, b)
    assert [d.at(s) is b for s in range(10, 15)] == [False, False, False, True, True]
    d0 = CommandDelay(0, a)
    d0.push(10, b)
    assert d0.at(10) is b


def _floating(profile: Profile):
    """The robot held in the air without gravity: a leg moves freely, driven by its motor alone."""
    sim = Simulator(WorldConfig())
    sim.model.opt.gravity[:] = 0.0
    sim.reset()
    sim.data.qpos[2] += 0.5
    mujoco.mj_forward(sim.model, sim.data)
    plant = make_plant(sim, profile, 0)
    if plant is not None:
        plant.reset(sim.state())
    return sim, plant


def _max_speed(profile: Profile, steps: int = 240) -> tuple[float, float]:
    sim, plant = _floating(profile)
    j = sim.robot.joint_names.index("RF_KFE")
    q = sim.robot.nominal_joint_pos_rad.copy()
    q[j] += 2.0  # a 2 rad step: kp * 2 rad saturates the drive
    cmd = JointCommand(joint_pos_target_rad=q)
    top = 0.0
    for _ in range(steps):
        if plant is None:
            sim.apply(cmd)
            sim.step(1)
        else:
            plant.apply(cmd)
            plant.step(1)
        top = max(top, abs(sim.data.qvel[sim.joint_dof[j]]))
    return top, float(sim.data.qpos[7 + j] - sim.robot.nominal_joint_pos_rad[j])


def test_velocity_limit_is_enforced():
    ideal_top, _ = _max_speed(Profile())
    assert ideal_top > 20.0  # ideal joints: nothing stops a light link (so the check below can fail)
    env = Profile(name="env", actuation=ActuationConfig(velocity_limit_rad_s=7.5, full_torque_speed_rad_s=2.5))
    top, moved = _max_speed(env)
    assert top <= 7.5 + 0.02
    assert top > 7.3  # it does reach the limit: the envelope limits, it does not just slow everything
    assert moved == pytest.approx(2.0, abs=0.01)  # and the joint still gets to its target


def test_delay_shifts_a_command_by_exactly_the_configured_time():
    dt = WorldConfig().physics_dt_s
    seen = {}
    for delay_steps in (0, 3):
        act = ActuationConfig(velocity_limit_rad_s=7.5, full_torque_speed_rad_s=2.5, command_delay_s=delay_steps * dt)
        prof = Profile(name="d", actuation=act)
        sim, plant = _floating(prof)
        n = sim.robot.n_joints
        a, b = JointCommand(torque_ff_nm=np.full(n, 1.0)), JointCommand(torque_ff_nm=np.full(n, 2.0))
        ctrl = []
        for step in range(20):
            if step == 0:
                plant.apply(a)
            if step == 10:
                plant.apply(b)
            plant.step(1)
            ctrl.append((float(sim.data.time), sim.data.ctrl[sim.ff_ids].copy()))
        first_b = next(t for t, c in ctrl if np.all(c == 2.0))
        seen[delay_steps] = first_b
    assert seen[3] - seen[0] == pytest.approx(3 * dt, abs=1e-12)


def test_drive_adds_the_encoder_error_to_mujocos_pd():
    drive = Drive(ActuationConfig(), np.full(2, 400.0), np.full(2, 10.0), np.full(2, 80.0))
    cmd = JointCommand(joint_pos_target_rad=np.array([0.1, 0.0]))
    plan = drive.plan(cmd, np.array([0.01, 0.0]), np.zeros(2), np.array([0.0, 0.0]), np.zeros(2))
    # drive wants 400 * (0.1 - 0.01) = 36; MuJoCo's PD gives 400 * 0.1 = 40 on the truth: -4 N m on top
    assert plan.pd_on.all() and plan.torque_nm[0] == pytest.approx(-4.0)
    assert plan.desired_nm[0] == pytest.approx(36.0)
    big = drive.plan(
        JointCommand(joint_pos_target_rad=np.array([1.0, 0.0])), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2)
    )
    assert not big.pd_on[0] and big.torque_nm[0] == 80.0  # saturated: the bound, PD off for that joint


def test_joint_friction_and_damping_are_written_and_undone():
    sim = Simulator(WorldConfig())
    built = sim.model.dof_damping[sim.joint_dof].copy()
    real = load_profile("realistic")
    plant = make_plant(sim, real, 0)
    assert plant is not None
    assert np.all(sim.model.dof_damping[sim.joint_dof] == real.actuation.damping_nm_s_per_rad)
    assert np.all(sim.model.dof_frictionloss[sim.joint_dof] == real.actuation.friction_nm)
    assert make_plant(sim, Profile(), 0) is None
    assert np.array_equal(sim.model.dof_damping[sim.joint_dof], built)
    assert np.all(sim.model.dof_frictionloss[sim.joint_dof] == 0.0)
