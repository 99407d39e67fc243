"""``pedibench viewer``: MuJoCo's interactive viewer, with a foot target you drag.

The target is a mocap body (a magenta sphere, no collision) added to the scenario's world model;
double-click it and Ctrl + right-drag moves it. Every control period the live loop
(``LiveSession.step``) reads the target's world position, expresses it in the frame the controller
declared, exactly as the episode runner does (``pedibench.core.frames.express``, with the control frame
locked at reset), and applies the controller's command. Keys (handled at the next step, never from
the viewer's thread): ``7`` toggles a push on the base, ``8`` a force on the swing foot, ``9`` resets
the robot, the controller and the target. (MuJoCo's own keys use every letter and 0-5; its
Backspace resets the model to its zero pose, not to pedibench's stance: use 9.)

Everything but the window (``run_viewer``) runs headless, so the loop, the keys and the pushes are
tested without a display.
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from pedibench.control.protocol import Controller, make_controller
from pedibench.core.errors import PedibenchError, UnknownNameError
from pedibench.core.frames import ControlFrame, express
from pedibench.harness.experiment import list_experiments, load_experiment
from pedibench.robots.spec import DEFAULT_ROBOT, ROBOTS, get_robot_spec
from pedibench.sim.world import (
    ForceDisturbance,
    Simulator,
    WorldConfig,
    build_world_spec,
    scaled_terrain,
    steps_per_period,
)

KEY_PUSH = ord("7")
KEY_FOOT_FORCE = ord("8")
KEY_RESET = ord("9")
TARGET_BODY = "pedibench_target"
TARGET_RGBA = (1.0, 0.1, 0.9, 0.8)
TARGET_RADIUS_M = 0.035


class ViewerError(PedibenchError, RuntimeError):
    """The viewer cannot open (no display) or was given a scenario it does not know."""


def resolve_scenario(name: str, robot: str) -> tuple[WorldConfig, tuple]:
    """``flat``, ``rough`` or ``EXPERIMENT[/SCENARIO]`` -> (world, disturbances) of that scenario, scaled to
    ``robot`` as ``pedibench run --robot`` scales it (experiments/README.md)."""
    if name in ("flat", "rough"):
        terrain = scaled_terrain(name, 0, get_robot_spec(robot).length_scale)
        return WorldConfig(robot=robot, terrain=terrain), ()
    exp_name, _, sc_name = name.partition("/")
    if exp_name not in list_experiments():
        raise UnknownNameError("scenario", name, ["flat", "rough", *list_experiments()])
    from dataclasses import replace

    from pedibench.media.video import choose_episode

    exp = load_experiment(exp_name, robot=robot)
    spec = choose_episode(exp, 0, scenario=sc_name or None).spec
    return replace(spec.world, robot=robot), spec.disturbances


def _world_model_with_target(robot, cfg: WorldConfig) -> mujoco.MjModel:
    """``build_world_model`` plus the target: a mocap body with one sphere that collides with nothing."""
    spec = build_world_spec(robot, cfg)
    body = spec.worldbody.add_body(name=TARGET_BODY, mocap=True)
    body.add_geom(
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[TARGET_RADIUS_M, 0, 0],
        contype=0,
        conaffinity=0,
        rgba=list(TARGET_RGBA),
    )
    return spec.compile()


def viewer_simulator(world: WorldConfig, disturbances: tuple = ()) -> tuple[Simulator, int]:
    """A ``Simulator`` of ``world`` whose model also has the draggable target (a mocap body that
    neither collides nor has joints, so the robot's physics is that of the plain world).

    ``Simulator`` has no hook for extra bodies, so its model builder is swapped for the length of
    the constructor: everything else (indices, task-scene runtime, reset) is the simulator's own.
    Returns (simulator, mocap index of the target).
    """
    import pedibench.sim.world as world_module

    plain = world_module.build_world_model
    world_module.build_world_model = _world_model_with_target
    try:
        sim = Simulator(world, disturbances)
    finally:
        world_module.build_world_model = plain
    return sim, int(sim.model.body_mocapid[sim.model.body(TARGET_BODY).id])


@dataclass
class LiveSession:
    """The live loop's state: one simulator, one controller, the dragged target and the toggles."""

    sim: Simulator
    controller: Controller
    mocap: int
    push_n: tuple[float, float, float] = (100.0, 0.0, 0.0)  # world frame, at the base origin
    foot_force_n: tuple[float, float, float] = (0.0, 0.0, -30.0)  # world frame, at the swing foot
    push_on: bool = False
    foot_force_on: bool = False
    control: ControlFrame | None = None
    target_for_controller: np.ndarray | None = None  # the last goal handed to the controller, its frame
    pending: list[int] = field(default_factory=list)
    n_ctrl: int = 1
    scenario_disturbances: tuple = ()  # the scenario's own (kept; the toggles add to them)

    def __post_init__(self):
        self.scenario_disturbances = tuple(self.sim.disturbances)
        dt = self.sim.cfg.physics_dt_s
        c = self.controller.control_dt_s
        self.n_ctrl = steps_per_period(dt, c) if c else 1
        self.reset()

    @property
    def target_world(self) -> np.ndarray:
        """(3,) m, the dragged target."""
        return self.sim.data.mocap_pos[self.mocap].copy()

    def reset(self) -> None:
        """Robot back to its stance, controller reset, target on the swing foot, forces off."""
        state = self.sim.reset()
        self.controller.reset(self.sim.robot, state)
        self.control = ControlFrame.lock(state)
        self.sim.data.mocap_pos[self.mocap] = state.foot_pos_world[self.sim.robot.spec.swing_index]
        self.push_on = self.foot_force_on = False
        self._set_forces()
        self.target_for_controller = None

    def on_key(self, keycode: int) -> None:
        """The viewer's key callback: only queues the key (it runs on the viewer's thread)."""
        if keycode in (KEY_PUSH, KEY_FOOT_FORCE, KEY_RESET):
            self.pending.append(keycode)

    def _handle_keys(self) -> list[str]:
        said = []
        while self.pending:
            key = self.pending.pop(0)
            if key == KEY_RESET:
                self.reset()
                said.append("reset")
            elif key == KEY_PUSH:
                self.push_on = not self.push_on
                said.append(f"base push {'on' if self.push_on else 'off'}")
            elif key == KEY_FOOT_FORCE:
                self.foot_force_on = not self.foot_force_on
                said.append(f"foot force {'on' if self.foot_force_on else 'off'}")
            self._set_forces()
        return said

    def _set_forces(self) -> None:
        """The toggled forces as the simulator's own constant disturbances (applied inside ``sim.step``)."""
        dist = list(self.scenario_disturbances)
        if self.push_on:
            dist.append(ForceDisturbance("base", self.push_n))
        if self.foot_force_on:
            dist.append(ForceDisturbance(self.sim.robot.spec.swing_leg, self.foot_force_n))
        self.sim.disturbances = tuple(dist)
        self.sim.data.xfrc_applied[:] = 0.0  # the simulator clears it only while it has disturbances

    def step(self) -> list[str]:
        """One control period: keys, target -> controller frame, command, physics. Returns what the
        keys did (e.g. ``["base push on"]``)."""
        said = self._handle_keys()
        state = self.sim.state()
        assert self.control is not None
        target = express(self.target_world, self.controller.target_frame, state, self.control)
        self.target_for_controller = target
        self.sim.apply(self.controller.compute(state, target))
        self.sim.step(self.n_ctrl)
        return said

    @property
    def period_s(self) -> float:
        return self.n_ctrl * self.sim.cfg.physics_dt_s


def make_session(
    controller: str,
    robot: str | None = None,
    scenario: str = "flat",
    push_n: float = 100.0,
    foot_force_n: float = 30.0,
) -> LiveSession:
    """Build everything the viewer needs; every bad name fails here, before a window opens."""
    robot = robot or DEFAULT_ROBOT
    if robot not in ROBOTS:
        raise UnknownNameError("robot", robot, ROBOTS)
    for v, what in ((push_n, "--push-n"), (foot_force_n, "--foot-force-n")):
        if not math.isfinite(v):
            raise ViewerError(f"{what} must be finite, got {v}")
    world, dist = resolve_scenario(scenario, robot)
    sim, mocap = viewer_simulator(world, dist)
    ctrl = make_controller(controller, sim.robot)
    return LiveSession(sim, ctrl, mocap, push_n=(push_n, 0.0, 0.0), foot_force_n=(0.0, 0.0, -foot_force_n))


def run_viewer(
    controller: str,
    robot: str | None = None,
    scenario: str = "flat",
    push_n: float = 100.0,
    foot_force_n: float = 30.0,
    max_wall_s: float | None = None,
) -> int:
    """Open the window and run the live loop in real time until it is closed (or ``max_wall_s``).
    Returns the number of control steps run."""
    session = make_session(controller, robot, scenario, push_n, foot_force_n)
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ViewerError("the viewer needs a display (DISPLAY is not set); try xvfb-run, or `pedibench video`")
    import mujoco.viewer

    print(
        f"pedibench viewer: {controller}; drag the magenta target (double-click, then Ctrl + right-drag); "
        f"keys: 7 base push {push_n:g} N, 8 foot force {foot_force_n:g} N, 9 reset",
        flush=True,
    )
    steps = 0
    before = set(threading.enumerate())
    try:
        handle = mujoco.viewer.launch_passive(session.sim.model, session.sim.data, key_callback=session.on_key)
    except Exception as exc:  # noqa: BLE001 - a window that cannot open is one line, not a traceback
        raise ViewerError(f"cannot open the viewer: {type(exc).__name__}: {exc}") from None
    window_threads = [t for t in threading.enumerate() if t not in before]
    try:
        steps = _live_loop(session, handle, max_wall_s)
    finally:
        handle.close()
        for t in window_threads:  # let the window tear down its GL context before Python exits (else: segfault)
            t.join(timeout=10.0)
    print(f"viewer closed after {steps} control steps ({session.sim.data.time:.1f} s simulated)", flush=True)
    return steps


def _live_loop(session: LiveSession, handle, max_wall_s: float | None) -> int:
    """Step ``session`` in real time while the window is open; returns the number of steps."""
    steps = 0
    handle.cam.lookat[:] = session.sim.data.qpos[:3]
    handle.cam.distance = 2.5
    wall0 = time.perf_counter()
    sim_t0 = session.sim.data.time
    fell = False
    while handle.is_running():
        with handle.lock():
            for line in session.step():
                print(line, flush=True)
                if line == "reset":
                    wall0, sim_t0, fell = time.perf_counter(), session.sim.data.time, False
            if not fell and session.sim.fallen():
                fell = True
                print("the robot fell; press 9 to reset", flush=True)
        handle.sync()
        steps += 1
        elapsed = time.perf_counter() - wall0
        if max_wall_s is not None and elapsed >= max_wall_s:
            break
        ahead = (session.sim.data.time - sim_t0) - elapsed
        if ahead > 0:
            time.sleep(ahead)
    return steps
