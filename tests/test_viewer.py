"""pedibench viewer: the live loop, keys and pushes without a window; the window under Xvfb if present."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from pedibench.cli import main
from pedibench.core.errors import UnknownNameError
from pedibench.core.frames import Frame, world_to_base
from pedibench.core.state import JointCommand
from pedibench.media.viewer import (
    KEY_FOOT_FORCE,
    KEY_PUSH,
    KEY_RESET,
    TARGET_BODY,
    LiveSession,
    make_session,
    resolve_scenario,
    viewer_simulator,
)
from pedibench.sim.world import Simulator, WorldConfig


class _Recorder:
    """Holds the nominal pose and remembers every target it is given (in the base frame)."""

    name = "recorder"
    target_frame = Frame.BASE
    control_dt_s = 0.02

    def reset(self, robot, state):
        self.q = robot.nominal_joint_pos_rad.copy()
        self.targets = []

    def compute(self, state, target):
        self.targets.append((state, np.array(target)))
        return JointCommand(joint_pos_target_rad=self.q)


@pytest.fixture(scope="module")
def ik_session():
    return make_session("fixed_base_ik")


def test_a_moved_target_changes_the_goal_and_the_foot_follows(ik_session):
    s = ik_session
    s.reset()
    swing = s.sim.robot.spec.swing_index
    start = s.target_world
    assert np.allclose(start, s.sim.state().foot_pos_world[swing])  # the target starts on the foot
    for _ in range(50):  # 1 s: the controller moves into its three-leg stance
        s.step()
    before = s.target_for_controller.copy()
    s.sim.data.mocap_pos[s.mocap] = start + [0.15, 0.0, 0.12]  # what dragging does
    s.step()
    goal = s.target_for_controller
    assert np.allclose(goal - before, [0.15, 0.0, 0.12], atol=1e-12)  # fixed_base_ik: control frame
    assert np.allclose(goal, s.control.from_world(s.target_world), atol=1e-12)
    err0 = np.linalg.norm(s.sim.state().foot_pos_world[swing] - s.target_world)
    for _ in range(75):
        s.step()
    err1 = np.linalg.norm(s.sim.state().foot_pos_world[swing] - s.target_world)
    assert err0 > 0.12 and err1 < 0.03, (err0, err1)


def test_the_target_is_dragged_the_way_the_viewer_drags_it(ik_session):
    """The window's sync() moves a selected mocap body with mjv_applyPerturbPose(..., 0)."""
    import mujoco

    s = ik_session
    s.reset()
    m, d = s.sim.model, s.sim.data
    pert = mujoco.MjvPerturb()
    mujoco.mjv_defaultPerturb(pert)
    pert.select = m.body(TARGET_BODY).id
    pert.active = int(mujoco.mjtPertBit.mjPERT_TRANSLATE)
    pert.refquat[:] = d.mocap_quat[s.mocap]
    pert.refpos[:] = s.target_world + [0.1, -0.05, 0.2]
    mujoco.mjv_applyPerturbPose(m, d, pert, 0)
    assert np.allclose(s.target_world, pert.refpos)
    s.step()
    assert np.allclose(s.target_for_controller, s.control.from_world(pert.refpos), atol=1e-12)


def test_the_target_reaches_a_base_frame_controller_in_its_frame():
    sim, mocap = viewer_simulator(WorldConfig())
    ctrl = _Recorder()
    s = LiveSession(sim, ctrl, mocap)
    assert s.n_ctrl == 8  # 0.02 s at 400 Hz
    sim.data.mocap_pos[mocap] = [0.7, -0.3, 0.4]
    for _ in range(5):
        s.step()
    for state, target in ctrl.targets:
        assert np.allclose(target, world_to_base([0.7, -0.3, 0.4], state), atol=1e-12)
    assert sim.data.time == pytest.approx(5 * 0.02)


def test_keys_toggle_the_push_and_the_foot_force_and_reset(ik_session):
    s = ik_session
    s.reset()
    base, foot = s.sim.base_body, s.sim.foot_bodies[s.sim.robot.spec.swing_index]
    s.on_key(KEY_PUSH)
    assert not s.push_on  # the key is only queued (viewer thread); the loop applies it
    assert s.step() == ["base push on"]
    assert np.allclose(s.sim.data.xfrc_applied[base, :3], s.push_n)
    s.on_key(KEY_FOOT_FORCE)
    s.on_key(ord("Q"))  # not ours: ignored
    assert s.step() == ["foot force on"]
    assert np.allclose(s.sim.data.xfrc_applied[foot, :3], s.foot_force_n)
    assert np.allclose(s.sim.data.xfrc_applied[base, :3], s.push_n)
    s.on_key(KEY_PUSH)
    assert s.step() == ["base push off"]
    assert np.allclose(s.sim.data.xfrc_applied[base], 0) and np.allclose(
        s.sim.data.xfrc_applied[foot, :3], s.foot_force_n
    )
    for _ in range(20):
        s.step()
    s.sim.data.mocap_pos[s.mocap] += 0.3
    s.on_key(KEY_RESET)
    assert s.step() == ["reset"]
    assert s.sim.data.time == pytest.approx(s.period_s)  # reset, then one step
    assert not s.push_on and not s.foot_force_on and not s.sim.disturbances
    assert np.allclose(s.sim.data.xfrc_applied, 0)
    at_start = Simulator(WorldConfig()).reset().foot_pos_world[s.sim.robot.spec.swing_index]
    assert np.allclose(s.target_world, at_start, atol=1e-9)  # back on the foot's start position


def test_a_pushed_robot_moves_more_than_an_unpushed_one():
    drift = {}
    for push in (False, True):
        s = make_session("stand", push_n=150.0)
        if push:
            s.on_key(KEY_PUSH)
        x0 = s.sim.data.qpos[0]
        for _ in range(40):
            s.step()
        drift[push] = s.sim.data.qpos[0] - x0
    assert drift[True] > drift[False] + 0.01, drift


@pytest.mark.parametrize("scenario", ["flat", "door_push"])  # door_push: a task scene with its own runtime
def test_the_target_body_does_not_change_the_physics(scenario):
    world, dist = resolve_scenario(scenario, "anymal_c")
    plain = Simulator(world, dist)
    with_target, _ = viewer_simulator(world, dist)
    assert (plain.scene is None) == (with_target.scene is None) == (scenario == "flat")
    cmd = JointCommand(joint_pos_target_rad=plain.robot.nominal_joint_pos_rad + 0.05)
    for sim in (plain, with_target):
        sim.apply(cmd)
        for _ in range(25):
            sim.step(8)
    assert np.array_equal(plain.data.qpos, with_target.data.qpos)


def test_scenarios():
    world, dist = resolve_scenario("rough", "anymal_c")
    assert world.terrain.kind == "rough" and dist == ()
    world, dist = resolve_scenario("slippery/mu0.1/+x/30N", "anymal_c")
    assert world.friction == pytest.approx(0.1) and len(dist) == 1 and dist[0].force_n == (30.0, 0.0, 0.0)
    s = make_session("stand", scenario="slippery/mu0.1/+x/30N")
    s.on_key(KEY_PUSH)
    s.step()
    assert len(s.sim.disturbances) == 2  # the scenario's own force stays beside the toggled push
    with pytest.raises(UnknownNameError):
        resolve_scenario("icy", "anymal_c")
    with pytest.raises(UnknownNameError):
        resolve_scenario("slippery/mu0.9", "anymal_c")


@pytest.mark.parametrize(
    "argv, message",
    [
        (["viewer", "-c", "nope"], "unknown controller 'nope'"),
        (["viewer", "-c", "stand", "--robot", "spot"], "unknown robot 'spot'"),
        (["viewer", "-c", "stand", "--scenario", "icy"], "unknown scenario 'icy'"),
        (["viewer", "-c", "stand"], "needs a display"),
    ],
)
def test_bad_viewer_arguments_are_one_line(capsys, monkeypatch, argv, message):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


KEYS = """
{exe} -m pedibench.cli viewer -c fixed_base_ik --seconds 4 &
P=$!
if command -v xdotool >/dev/null; then
  for i in $(seq 120); do  # the window opens after the imports: up to a minute on a loaded machine
    W=$(xdotool search --name MuJoCo 2>/dev/null | head -1)
    [ -n "$W" ] && break
    sleep 0.5
  done
  sleep 0.5
  xdotool key --window "$W" 7
  sleep 0.3
  xdotool key --window "$W" 9
fi
wait $P
"""


@pytest.mark.skipif(shutil.which("xvfb-run") is None, reason="Xvfb is not installed (apt-get install xvfb)")
def test_window_smoke_under_xvfb():
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    p = subprocess.run(
        ["xvfb-run", "-a", "-s", "-screen 0 800x600x24", "bash", "-c", KEYS.format(exe=sys.executable)],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    assert "viewer closed after" in p.stdout
    steps = int(p.stdout.split("viewer closed after ")[1].split()[0])
    assert steps > 50  # about 200 at 50 Hz in 4 s; a stalled loop would not get there
    if shutil.which("xdotool"):  # keys sent to the real window reach the loop
        assert "base push on" in p.stdout and "reset" in p.stdout
