"""Task scenes: success detectors, [scene] validation, seeded poses, the world-side object
logic, and a short smoke run through sweep, summary, figure and SUMMARY.md."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from pedibench.core.errors import ExperimentFileError
from pedibench.harness.experiment import load_experiment, parse_experiment
from pedibench.harness.scenes import (
    WALKING_KINDS,
    backpack_success,
    box_success,
    button_success,
    door_success,
    fridge_success,
    parse_scene_table,
    score,
)
from pedibench.report.summary import scene_figures
from pedibench.reproduce import controllers_for, scenes_block
from pedibench.robots.model import load_robot
from pedibench.sim.scene_objects import RELEASED_CONAFFINITY, RELEASED_CONTYPE, SCENE_KINDS, SceneConfig
from pedibench.sim.world import Simulator, WorldConfig

SCENE_FILES = ("box_push", "door_push", "button_press", "button_press_low", "backpack_transport", "fridge_pull")
T = np.linspace(0.0, 5.0, 101)  # 0.05 s steps


def ramp(t0: float, t1: float, top: float) -> np.ndarray:
    """0 until t0, linear to ``top`` at t1, then held."""
    return np.clip((T - t0) / (t1 - t0), 0.0, 1.0) * top


# ------------------------------------------------------------------------------------------ detectors
def test_button_detector():
    quiet = np.full_like(T, 5.0)
    ok = button_success(T, ramp(1.0, 2.0, 0.008), quiet, click_depth_m=0.005, force_limit_n=40.0)
    assert ok.success and ok.time_to_success_s == pytest.approx(1.65, abs=0.051)  # 0.005 of 0.008 at 5/8 of 1 s
    short = button_success(T, ramp(1.0, 2.0, 0.0045), quiet, 0.005, 40.0)
    assert not short.success and short.time_to_success_s is None
    hard = quiet.copy()
    hard[60] = 41.0  # one sample over the limit fails a press that travelled far enough
    assert not button_success(T, ramp(1.0, 2.0, 0.008), hard, 0.005, 40.0).success
    hard[60] = 39.9
    assert button_success(T, ramp(1.0, 2.0, 0.008), hard, 0.005, 40.0).success


def test_door_detector_needs_the_latch_first():
    latch, open_ = math.radians(20), math.radians(30)
    handle = ramp(1.0, 1.5, math.radians(35))
    door = ramp(2.0, 3.0, math.radians(40))
    ok = door_success(T, handle, door, latch, open_)
    assert ok.success and 2.0 < ok.time_to_success_s < 3.0
    assert not door_success(T, handle, ramp(2.0, 3.0, math.radians(29)), latch, open_).success  # not far enough
    assert not door_success(T, ramp(1.0, 1.5, math.radians(19)), door, latch, open_).success  # handle short
    # opened (e.g. forced) before the handle passed the latch, then closed again: no success
    early = np.where(T < 1.0, math.radians(35), 0.0)
    assert not door_success(T, ramp(3.0, 3.5, math.radians(35)), early, latch, open_).success


def test_fridge_detector():
    ok = fridge_success(T, ramp(2.0, 4.0, math.radians(45)), math.radians(30))
    assert ok.success and ok.time_to_success_s == pytest.approx(2.0 + 2.0 * 30 / 45, abs=0.051)
    assert not fridge_success(T, ramp(2.0, 4.0, math.radians(29)), math.radians(30)).success
    sc = SceneConfig("fridge_pull", 0.8, 0.15)
    reads = [{"force_n": 3.0, "door_rad": float(a)} for a in ramp(2.0, 4.0, math.radians(45))]
    assert score(sc, T, reads, fallen=False, peak_force_n=3.0)["success"]


def test_box_detector():
    ok = box_success(T, ramp(1.0, 4.0, 0.35), need_m=0.3)
    assert ok.success and ok.time_to_success_s == pytest.approx(1.0 + 3.0 * 0.3 / 0.35, abs=0.051)
    assert not box_success(T, ramp(1.0, 4.0, 0.29), 0.3).success
    assert not box_success(T, -ramp(1.0, 4.0, 0.5), 0.3).success  # pushed into the path, not out of it


def test_backpack_detector():
    yaw = math.radians(30)
    sc = SceneConfig("backpack_transport", 1.5, -0.25, yaw)
    R = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    released = T >= 2.0

    def drop(local_xy, rest_z=0.09):
        """Carried 0.5 m up above box-frame point ``local_xy``, released at 2 s, then falling to ``rest_z``."""
        xy = np.array([1.5, -0.25]) + R @ np.asarray(local_xy, float)
        z = np.where(T < 2.0, 0.5, np.maximum(rest_z, 0.5 - 4.9 * (T - 2.0) ** 2))
        return np.column_stack([np.tile(xy, (len(T), 1)), z])

    ok = backpack_success(T, drop([0.0, 0.0]), released, sc)
    assert ok.success and 2.0 < ok.time_to_success_s < 2.5
    assert not backpack_success(T, drop([0.0, 0.0]), np.zeros(len(T)), sc).success  # never released
    assert not backpack_success(T, drop([0.0, 0.0], rest_z=0.25), released, sc).success  # stuck on the rim (0.2 m)
    assert not backpack_success(T, drop([0.25, 0.0]), released, sc).success  # beside it: the inner half width is 0.22
    # (0.2, 0.2) in the box's frame is inside; in the world frame it lies 0.27 m to the side of the centre
    assert backpack_success(T, drop([0.2, 0.2]), released, sc).success
    world_offset = R @ [0.2, 0.2]
    assert abs(world_offset[1]) > 0.22


def test_a_fall_fails_the_episode():
    sc = SceneConfig("box_push", 0.58, -0.25)
    reads = [{"force_n": 1.0, "box_x_m": 0.58, "box_y_m": -0.25 - d} for d in ramp(1.0, 4.0, 0.4)]
    assert score(sc, T, reads, fallen=False, peak_force_n=9.0)["success"]
    fell = score(sc, T, reads, fallen=True, peak_force_n=9.0)
    assert not fell["success"] and fell["time_to_success_s"] is None and fell["peak_force_n"] == 9.0


# ------------------------------------------------------------------------------------- scene files
@pytest.mark.parametrize("name", SCENE_FILES)
@pytest.mark.parametrize("quick", [False, True])
def test_scene_files_load_with_seeded_poses(name, quick):
    exp = load_experiment(name, quick=quick)
    assert exp.kind == "scene" and exp.record_series
    robot = load_robot(exp.robot)
    eps = exp.episodes(robot, seed=3)
    assert len(eps) == exp.scene.n_episodes * len(exp.scenarios)
    poses = [(s.world.scene.x_m, s.world.scene.y_m, s.world.scene.yaw_rad) for _, _, s, _ in eps]
    assert poses == [
        (s.world.scene.x_m, s.world.scene.y_m, s.world.scene.yaw_rad) for _, _, s, _ in exp.episodes(robot, 3)
    ]
    assert len(set(poses)) == len(poses)  # every episode its own pose
    assert poses != [
        (s.world.scene.x_m, s.world.scene.y_m, s.world.scene.yaw_rad) for _, _, s, _ in exp.episodes(robot, 4)
    ]
    for _, _, spec, _ in eps:
        assert spec.target_frame == "world" and spec.targets and spec.targets[-1][0] < spec.duration_s
        jx, jy = exp.scene.position_jitter_m
        assert abs(spec.world.scene.x_m - exp.scene.position_m[0]) <= jx + 1e-12
        assert abs(spec.world.scene.y_m - exp.scene.position_m[1]) <= jy + 1e-12
    if not quick:
        assert exp.scene.n_episodes >= 10


def test_targets_follow_the_object():
    """The script is written relative to the object: moving the object moves the scripted targets with it."""
    raw = load_experiment("box_push").raw
    a = parse_experiment({**raw, "scene": {**raw["scene"], "position_jitter_m": [0, 0], "yaw_jitter_deg": 0}}, "a")
    b = parse_experiment(
        {
            **raw,
            "scene": {**raw["scene"], "position_m": [0.63, -0.2], "position_jitter_m": [0, 0], "yaw_jitter_deg": 0},
        },
        "b",
    )
    robot = load_robot("anymal_c")
    sa, sb = a.episodes(robot, 0)[0][2].targets, b.episodes(robot, 0)[0][2].targets
    assert [t for t, _ in sa] == [t for t, _ in sb]
    ta, tb = np.array([p for _, p in sa]), np.array([p for _, p in sb])
    moved = np.array([t for t, _ in sa]) >= a.settle_s + 1.8  # from beside the box on (before: lifting the foot)
    assert moved.sum() > 10
    np.testing.assert_allclose(tb[moved] - ta[moved], np.tile([0.05, 0.05, 0.0], (moved.sum(), 1)), atol=1e-9)


def _raw(**scene):
    return {
        "name": "s",
        "kind": "scene",
        "episode": {"duration_s": 2.0},
        "scenario": [{"name": "flat"}],
        "scene": {"kind": "box_push", **scene},
    }


@pytest.mark.parametrize(
    ("raw", "field"),
    [
        (_raw(kind="fridge"), "scene.kind"),
        (_raw(n_episodes=0), "scene.n_episodes"),
        (_raw(n_episodes=2.5), "scene.n_episodes"),
        (_raw(position_m=[0.5]), "scene.position_m"),
        (_raw(position_jitter_m=[-0.1, 0.0]), "scene.position_jitter_m"),
        (_raw(yaw_jitter_deg=120), "scene.yaw_jitter_deg"),
        (_raw(mass_kg="heavy"), "scene.mass_kg"),
        (_raw(mass_kg=-1.0), "scene.mass_kg"),
        (_raw(height_m_typo=0.3), "scene.height_m_typo"),
        (_raw(click_depth_m=0.005), "scene.click_depth_m"),  # a button parameter on a box
        ({**_raw(), "targets": {"sampler": "none"}}, "targets"),
        ({**_raw(), "sweep": {"param": "friction", "values": [0.5]}}, "sweep"),
        ({**_raw(), "kind": "tracking", "targets": {"sampler": "none"}}, "scene"),
        ({k: v for k, v in _raw().items() if k != "scene"}, "scene"),
    ],
)
def test_bad_scene_fields_are_named(raw, field):
    with pytest.raises(ExperimentFileError) as e:
        parse_experiment(raw, "x.toml")
    assert e.value.field == field


def test_scene_parameters_override_defaults():
    spec = parse_scene_table({"kind": "button_press", "height_m": 0.3, "force_limit_n": 25}, "x")
    sc = spec.sample(0, 0)
    assert sc.p("height_m") == 0.3 and sc.p("force_limit_n") == 25.0 and sc.p("click_depth_m") == 0.005
    assert (
        set(WALKING_KINDS) <= set(SCENE_KINDS) and parse_scene_table({"kind": "backpack_transport"}, "x").needs_walking
    )


def test_walking_scenes_run_only_walkers():
    ctrls = ["stand", "fixed_base_ik", "wbc_qp", "mpc_wbc"]
    assert controllers_for("backpack_transport", ctrls, needs_walking=True, walkers={"mpc_wbc"}) == ["mpc_wbc"]
    assert controllers_for("box_push", ctrls, needs_walking=False, walkers={"mpc_wbc"}) == ctrls[1:]


# ------------------------------------------------------------------------------------- world side
def test_scene_objects_leave_the_robot_state_alone():
    plain = Simulator(WorldConfig())
    sim = Simulator(WorldConfig(scene=SceneConfig("door_push", 0.65, -0.45)))
    assert sim.model.nq == plain.model.nq + 2  # door and handle hinges after the robot's coordinates
    a, b = plain.reset(), sim.reset()
    np.testing.assert_allclose(b.joint_pos_rad, a.joint_pos_rad, atol=0)
    assert b.joint_vel_rad_s.shape == (12,) and b.joint_torque_nm.shape == (12,)


def test_door_latch_releases_past_the_handle_angle():
    sim = Simulator(WorldConfig(scene=SceneConfig("door_push", 1.5, -0.45)))  # out of the robot's way
    rt, d = sim.scene, sim.data
    hinge = rt.qadr["door"]
    door_dof = sim.model.jnt_dofadr[rt.jid["door"]]

    def push(seconds):
        for _ in range(int(seconds / sim.cfg.physics_dt_s)):
            d.qfrc_applied[door_dof] = 20.0  # 20 N m opening the door
            sim.step(1)

    push(0.5)
    assert rt.latched and d.qpos[hinge] < 0.01  # latched: the bolt holds it
    d.qpos[rt.qadr["handle"]] = math.radians(21)  # the handle past its 20 deg latch angle
    sim.step(1)
    assert not rt.latched
    push(1.0)
    assert d.qpos[hinge] > math.radians(30)
    sim.reset()
    assert rt.latched and d.qpos[hinge] == 0.0


def test_backpack_is_released_over_the_box_and_lands_inside():
    """A box of almost no height right under the foot: the bag is over the opening at once and drops in."""
    sim = Simulator(WorldConfig())
    foot = sim.reset().foot_pos_world[1]
    sc = SceneConfig("backpack_transport", float(foot[0]), float(foot[1]), params=(("box_height_m", 0.002),))
    sim = Simulator(WorldConfig(scene=sc))
    sim.reset()
    reads = [sim.scene.read(sim.data)]
    assert not sim.scene.released and sim.data.eq_active[sim.scene.eq]
    for _ in range(200):
        sim.step(1)
    assert sim.scene.released and not sim.data.eq_active[sim.scene.eq]
    reads.append(sim.scene.read(sim.data))
    bag = np.array([[r["bag_x_m"], r["bag_y_m"], r["bag_z_m"]] for r in reads])
    # it fell onto the box's floor (0.02 m thick), inside the walls, and now collides with it
    assert bag[-1, 2] == pytest.approx(0.02 + sc.p("backpack_side_m") / 2, abs=0.01)
    assert bag[-1, 2] < bag[0, 2] - 0.01  # it started with its bottom 3 cm above the foot
    assert np.abs(bag[-1, :2] - [sc.x_m, sc.y_m]).max() < sc.p("box_inner_m") / 2


def test_a_released_backpack_lands_on_the_ground():
    """Released in the open (by hand), the bag must now collide with the ground, not fall through it."""
    sim = Simulator(WorldConfig(scene=SceneConfig("backpack_transport", 3.0, 0.0)))
    sim.reset()
    rt, d = sim.scene, sim.data
    d.eq_active[rt.eq] = 0
    rt._set_bag_collisions(RELEASED_CONTYPE, RELEASED_CONAFFINITY)
    a = rt.qadr["backpack"]
    d.qpos[a : a + 3] = [1.0, 0.6, 0.5]
    mujoco.mj_forward(sim.model, d)
    for _ in range(800):
        sim.step(1)
    assert d.qpos[a + 2] == pytest.approx(rt.scene.p("backpack_side_m") / 2, abs=0.005)
    assert not rt.released  # it was not over the box: the world never released it


def test_contact_force_counts_only_robot_object_contacts():
    sim = Simulator(WorldConfig(scene=SceneConfig("box_push", 0.58, -0.25)))
    sim.reset()
    for _ in range(100):
        sim.step(1)
    # the box rests on the ground (object-ground contacts) and the feet on the ground: no robot-object force
    assert sim.data.ncon > 4 and sim.scene.contact_force_n(sim.data) == 0.0 and sim.scene.peak_force_n == 0.0
    feet, _, _ = sim.contacts()
    assert feet.all()
    # the box dropped onto the RF foot: now there is one
    a = sim.scene.qadr["box"]
    foot = sim.state().foot_pos_world[1]
    sim.data.qpos[a : a + 3] = foot + [0.0, 0.0, 0.2]
    sim.data.qvel[sim.model.jnt_dofadr[sim.scene.jid["box"]] :][:6] = 0.0
    mujoco.mj_forward(sim.model, sim.data)
    for _ in range(100):
        sim.step(1)
    assert sim.scene.peak_force_n > 5.0  # ~25 N of box on the foot, more on impact


# ------------------------------------------------------------------------------------ smoke, end to end
def test_box_push_smoke_run(tmp_path):
    """Two quick box_push episodes with fixed_base_ik: rows, summary, figure and the SUMMARY.md table."""
    from pedibench.harness.sweep import run_experiment
    from pedibench.report.figures.check import layout_problems
    from pedibench.report.figures.data import load_run
    from pedibench.report.figures.registry import draw_run, plot_run
    from pedibench.report.summary import write_summary

    exp = load_experiment("box_push", quick=True)
    run_dir = run_experiment(exp, ["fixed_base_ik"], tmp_path, quick=True, workers=1, progress=False)
    s = write_summary(run_dir)["controllers"]["fixed_base_ik"]
    assert s["n_episodes"] == 2 and s["n_failed_episodes"] == 0
    assert s["success_rate"] == 1.0 and s["success_rate_ci95"][0] < 1.0 and s["fall_rate"] == 0.0
    assert 3.0 < s["time_to_success_s"] < exp.duration_s and s["peak_force_n"] > 5.0
    run = load_run(run_dir)
    for r in run.rows:
        ser = r["series"]["scene"]
        assert max(ser["out_of_path_m"]) >= 0.3 and max(ser["force_n"]) == pytest.approx(r["metrics"]["peak_force_n"])
    assert layout_problems(draw_run(run)) == []
    assert [p.suffix for p in plot_run(run_dir)] == [".png"]  # a quick table: PNG only
    md = scenes_block(tmp_path, {"backpack_transport": ["fixed_base_ik"]})
    assert "| box_push (2 episodes) | 1.00 [" in md


def test_scene_summary_figures():
    rows = [{"metrics": {"success": True, "time_to_success_s": t, "peak_force_n": f}} for t, f in ((2, 10), (4, 30))]
    rows += [{"metrics": {"success": False, "time_to_success_s": None, "peak_force_n": 50.0}}, {"metrics": None}]
    s = scene_figures(rows)
    assert (
        s["n_success"] == 2 and s["success_rate"] == 0.5 and s["success_rate_ci95"][0] < 0.5 < s["success_rate_ci95"][1]
    )
    assert s["time_to_success_s"] == 3.0 and s["peak_force_n"] == 30.0 and s["peak_force_n_max"] == 50.0


def test_a_scene_runs_under_the_realistic_profile():
    """The plant reads the robot's coordinates only, not the scene objects' that follow them."""
    from pedibench.fidelity.profile import load_profile
    from pedibench.harness.sweep import _run_one, jobs_for

    exp = load_experiment("box_push", quick=True)
    _, values = _run_one(next(iter(jobs_for(exp, ["fixed_base_ik"], 0, profile=load_profile("realistic")))))
    assert values["error"] is None
    assert values["metrics"]["success"] and not values["metrics"]["fallen"]
