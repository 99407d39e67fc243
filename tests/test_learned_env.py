"""Training env (learned/env.py): determinism, read-outs, curriculum, bench keys."""

import numpy as np
import pytest
from pedibench.learned.env import CurriculumConfig, EnvConfig, PedipulationEnv

from pedibench.robots.spec import ROBOTS


@pytest.fixture(scope="module")
def small_cfg():
    return EnvConfig(num_envs=6)


def _run(cfg, seed, n=6):
    env = PedipulationEnv(cfg, seed=seed)
    rng = np.random.default_rng(123)
    out = [env.obs.copy()]
    rews = []
    for _ in range(n):
        o, r, te, to, info = env.step(rng.normal(0, 0.3, (cfg.num_envs, 12)))
        out.append(o.copy())
        rews.append(r.copy())
    env.close()
    return np.array(out), np.array(rews)


def test_same_seed_same_trajectory_different_seed_differs(small_cfg):
    o1, r1 = _run(small_cfg, 7)
    o2, r2 = _run(small_cfg, 7)
    o3, _ = _run(small_cfg, 8)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)
    assert np.abs(o1 - o3).max() > 1e-3


def test_reset_stands_in_the_stance():
    cfg = EnvConfig(num_envs=4, obs_noise=False, init_joint_noise_rad=0.0, foot_force_max_n=0.0)
    env = PedipulationEnv(cfg, seed=0)
    env.terrain_scale = 0.0
    obs = env.reset(0)
    assert obs.shape == (4, 48)
    np.testing.assert_allclose(obs[:, 9:21], 0.0, atol=1e-9)  # joints at the default (stance) pose
    np.testing.assert_allclose(obs[:, 6:9], [[0, 0, -1]] * 4, atol=1e-9)  # level base
    for _ in range(25):  # 0.5 s of zero actions: the stance holds
        obs, r, te, to, info = env.step(np.zeros((4, 12)))
    assert not te.any()
    base_z = env.state[:, env.x_base_pos][:, 2]
    np.testing.assert_allclose(base_z, env.stance.base_pos_world[2], atol=0.03)
    # The swing foot stays lifted (its frame ~8 cm above the flat ground).
    assert np.all(env.sens[:, env.s_foot][:, 2] > 0.04)
    env.close()


def test_training_obs_equal_the_controller_obs_of_the_same_state():
    """The env and the ``learned`` controller must see one observation for one physics state.

    Sensors are evaluated before MuJoCo integrates, so obs built from them would lag the state
    by a physics sub-step (velocities differ by tens of rad/s at impacts); obs come from the state.
    """
    import mujoco
    from pedibench.learned.observations import observation_from_state

    from pedibench.sim.world import Simulator, WorldConfig

    cfg = EnvConfig(num_envs=4, obs_noise=False, init_joint_noise_rad=0.0)
    env = PedipulationEnv(cfg, seed=3)
    rng = np.random.default_rng(0)
    for _ in range(15):  # kicked joints: velocities and contacts change within each policy step
        obs, *_ = env.step(rng.uniform(-1.0, 1.0, (4, 12)))
    sim = Simulator(WorldConfig())
    d = sim.data
    for i in range(4):
        d.qpos[:] = env.state[i, 1 : 1 + sim.model.nq]
        d.qvel[:] = env.state[i, 1 + sim.model.nq : 1 + sim.model.nq + sim.model.nv]
        mujoco.mj_forward(sim.model, d)
        ref = observation_from_state(sim.state(), env.target_world[i], env.last_action[i], env.default_joint_pos)
        np.testing.assert_allclose(obs[i], ref, atol=1e-9)
    env.close()


def test_base_on_the_ground_terminates():
    cfg = EnvConfig(num_envs=2, obs_noise=False)
    env = PedipulationEnv(cfg, seed=0)
    env.state[0, 3] = 0.12  # drop env 0's base to the ground
    _, r, te, to, info = env.step(np.zeros((2, 12)))
    assert te[0] and not te[1]
    assert info["terms"]["termination"][0] == 1.0
    assert r[0] < -1.0  # -80 * dt = -1.6 dominates
    env.close()


def test_curriculum_boxes_grow_and_stop_at_the_final_box():
    c = CurriculumConfig()
    b0, b1 = c.box(0), c.box(1)
    assert b1.hi[0] == pytest.approx(b0.hi[0] + 0.2)
    assert b1.lo[1] == pytest.approx(b0.lo[1] - 0.2) and b1.hi[1] == pytest.approx(b0.hi[1] + 0.2)
    top = c.box(c.max_level)
    assert top == c.final and c.box(c.max_level + 3) == c.final
    assert 0 < c.max_level < 20
    # Level 0 contains the benchmark's close-range box seen from the stance base (shift ~(-0.035, 0.056)).
    assert b0.lo[0] <= 0.45 + 0.035 and b0.hi[0] >= 0.75 + 0.035
    assert b0.lo[1] <= -0.45 - 0.056 and b0.hi[1] >= -0.05 - 0.056


def test_bench_returns_documented_keys(monkeypatch):
    from pedibench.learned import bench as B

    # Inference timing needs the shipped policy; measure only the env part here.
    out_keys = {
        "train_env_steps_per_s",
        "raw_rollout_steps_per_s",
        "train_env_vs_raw_ratio",
        "learned_inference_us_median",
    }
    import pedibench.learned.policy as P

    if not P.DEFAULT_POLICY_PATH.exists():
        pytest.skip("no shipped policy yet")
    # A clock that moves 1 ms per reading: every timed stretch (10 env steps of 128 worlds, 10 bare
    # rollouts, one controller call) lasts 1 ms, so the figures follow from the sizes alone.
    from itertools import count
    from types import SimpleNamespace

    ticks = count()
    monkeypatch.setattr(B, "time", SimpleNamespace(perf_counter=lambda: next(ticks) * 1e-3))
    res = B.bench(quick=True)
    assert set(res) == out_keys
    assert res["train_env_steps_per_s"] == pytest.approx(128 * 10 / 1e-3, rel=1e-9)
    assert res["raw_rollout_steps_per_s"] == pytest.approx(128 * 10 / 1e-3, rel=1e-9)
    assert res["train_env_vs_raw_ratio"] == pytest.approx(1.0, rel=1e-9)
    assert res["learned_inference_us_median"] == pytest.approx(1e3, rel=1e-9)


def test_commands_come_from_the_current_box_with_start_box_replay():
    cfg = EnvConfig(num_envs=300, obs_noise=False)
    env = PedipulationEnv(cfg, seed=3)
    env.level = 3
    ids = np.arange(cfg.num_envs)
    env._sample_commands(ids)
    # Back into each env's control frame (origin and yaw at reset).
    c, s = np.cos(env.frame_yaw), np.sin(env.frame_yaw)
    d = env.target_world - env.frame_origin
    p = np.c_[c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]]
    box, start = cfg.curriculum.box(3), cfg.curriculum.box(0)
    assert np.all((p >= np.array(box.lo) - 1e-9) & (p <= np.array(box.hi) + 1e-9))
    replay = env.command_level == -1
    assert 0.2 < replay.mean() < 0.4
    assert np.all((p[replay] >= np.array(start.lo) - 1e-9) & (p[replay] <= np.array(start.hi) + 1e-9))
    assert np.all(env.command_level[~replay] == 3)
    env.close()


def test_range_replay_draws_each_command_from_the_box_of_a_uniform_level():
    from pedibench.learned.curriculum import Curriculum

    def inside(p, box):
        return np.all((p >= np.array(box.lo) - 1e-9) & (p <= np.array(box.hi) + 1e-9), axis=1)

    n, plain_cfg = 20000, CurriculumConfig(start_box_share=0.0)
    ranged_cfg = CurriculumConfig(start_box_share=0.0, range_replay=True)
    top = plain_cfg.max_level
    out = {}
    for name, cfg in (("plain", plain_cfg), ("ranged", ranged_cfg)):
        cur = Curriculum(cfg, n)
        cur.level = top
        out[name] = cur.sample(np.random.default_rng(0), np.arange(n))
        assert np.all(inside(out[name], cfg.final)) and np.all(cur.command_level == top)
    b0 = plain_cfg.box(0)
    # Uniform in the final box, level 0's box holds its volume share (~0.4 %); with range replay at
    # least the 1/11 of the commands drawn at level 0 itself.
    assert inside(out["plain"], b0).mean() < 0.01
    assert inside(out["ranged"], b0).mean() > 1 / (top + 1) - 0.01
    x_far = plain_cfg.box(4).hi[0]  # 1.6 m ahead: beyond level 4's front face, levels >= 5 only
    far_ranged, far_plain = (out[k][:, 0] > x_far for k in ("ranged", "plain"))
    assert 0.05 < far_ranged.mean() < far_plain.mean()  # far targets stay, fewer of them


def test_the_current_box_share_draws_that_share_of_the_ranged_commands_from_the_current_box():
    from pedibench.learned.curriculum import Curriculum

    n, level = 40000, 5
    b_prev = CurriculumConfig().box(level - 1)
    share_outside_prev = {}
    for share in (0.0, 0.5):
        cfg = CurriculumConfig(start_box_share=0.0, range_replay=True, current_box_share=share)
        cur = Curriculum(cfg, n)
        cur.level = level
        p = cur.sample(np.random.default_rng(0), np.arange(n))
        outside = ~np.all((p >= np.array(b_prev.lo)) & (p <= np.array(b_prev.hi)), axis=1)
        share_outside_prev[share] = outside.mean()  # only level 5's own box reaches outside level 4's
    # P(level 5) = 1/6 without the share, 0.5 + 0.5/6 with it; level 5's volume outside level 4's box
    # (~36 %) scales both alike, so their ratio is (0.5 + 0.5/6) / (1/6) = 3.5 (sampling noise ~4 %)
    np.testing.assert_allclose(share_outside_prev[0.5] / share_outside_prev[0.0], 3.5, rtol=0.12)
    top = CurriculumConfig().max_level
    # off (the default), the draws are those of the code before the field existed (c65c5ce, printed then),
    # and the generator is left where that code left it: older runs resume bit for bit
    top = CurriculumConfig().max_level
    cur = Curriculum(CurriculumConfig(range_replay=True), 4)
    cur.level = top
    rng = np.random.default_rng(3)
    np.testing.assert_array_equal(cur.sample(rng, np.arange(4)), [
        [1.7628038234540733, 0.24648610819310335, -0.36175206142354094],
        [0.5449071231064132, -0.280474350929583, -0.4140913798770225],
        [0.66329719850157, -0.37363962549375646, -0.4694784707719073],
        [0.7409031734902956, -0.36018357346156893, -0.14726078570902257]])  # fmt: skip
    assert rng.random() == 0.9734602747664127
    with pytest.raises(ValueError, match="with range_replay"):
        CurriculumConfig(current_box_share=0.5)
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        CurriculumConfig(range_replay=True, current_box_share=1.5)


def test_a_snapshot_older_than_a_curriculum_field_resumes_with_its_default():
    env = PedipulationEnv(_busy_cfg(), seed=0)
    snap = env.snapshot()
    env.close()
    del snap["config"]["curriculum"]["range_replay"]  # written before the field existed
    same = PedipulationEnv(_busy_cfg(), seed=0)
    assert same.snapshot_mismatch(snap) == []
    same.close()
    import dataclasses

    cur = dataclasses.replace(_busy_cfg().curriculum, range_replay=True)
    other = PedipulationEnv(_busy_cfg(curriculum=cur), seed=0)
    assert any("range_replay" in w for w in other.snapshot_mismatch(snap))
    other.close()


def _busy_cfg(**kw) -> EnvConfig:
    """Every evolving piece within 50 steps: pushes every 3, resamples every 5, episodes of 15, a level
    decision after every 12 finished commands with a threshold that always passes, replay on."""
    import dataclasses

    cur = dataclasses.replace(CurriculumConfig(), min_commands=12, advance_below_m=10.0)
    base = dict(num_envs=8, push_interval_s=0.06, command_resample_s=0.1, episode_s=0.3, curriculum=cur)
    return EnvConfig(**{**base, **kw})


def test_snapshot_restore_continues_bit_for_bit():
    rng = np.random.default_rng(1)
    actions = rng.normal(0, 0.5, (50, 8, 12))

    def steps(env, a, k0):
        out = []
        for k, act in enumerate(a):
            env.terrain_scale = 0.1 * ((k0 + k) % 10)  # a new roughness for every env that resets
            o, r, *_ = env.step(act)
            out.append((env.state.copy(), o.copy(), r.copy(), env.level))
        return out

    env = PedipulationEnv(_busy_cfg(), seed=0)
    steps(env, actions[:20], 0)  # past the first resets: envs hold different roughness scales
    snap = env.snapshot()
    straight = steps(env, actions[20:], 20)
    assert straight[-1][3] > 0  # the curriculum moved up while the test ran
    env.close()
    other = PedipulationEnv(_busy_cfg(nthread=1), seed=99)  # another seed and thread count
    other.restore(snap)
    resumed = steps(other, actions[20:], 20)
    other.close()
    for (s1, o1, r1, l1), (s2, o2, r2, l2) in zip(straight, resumed, strict=True):
        np.testing.assert_array_equal(s1, s2)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        assert l1 == l2


def test_restore_refuses_a_snapshot_of_another_config():
    a = PedipulationEnv(_busy_cfg(), seed=0)
    snap = a.snapshot()
    a.close()
    b = PedipulationEnv(_busy_cfg(friction_range=(0.2, 0.3)), seed=0)
    assert any("friction_range" in w for w in b.snapshot_mismatch(snap))
    from pedibench.learned.env import EnvSnapshotError

    with pytest.raises(EnvSnapshotError, match="friction_range") as e:
        b.restore(snap)
    assert any("friction_range" in r for r in e.value.reasons)
    b.close()


@pytest.mark.parametrize("robot_name", sorted(ROBOTS))
def test_contact_sensors_are_found_from_the_robot_spec(robot_name):
    """Hip/thigh sensors on the bodies of the hip joints, shank and swing-foot sensors on the geoms of the
    knee's body (split by the spec's foot keyword): as many as the robot has, none named by hand."""
    import mujoco
    from pedibench.learned.env import build_training_model

    from pedibench.robots.model import load_robot

    robot = load_robot(robot_name)
    rs = robot.spec
    m, groups = build_training_model(robot, EnvConfig(num_envs=1))

    def objects(group: str) -> list[tuple[int, int]]:
        return [(int(m.sensor(n).objtype), int(m.sensor(n).objid)) for n in groups[group]]

    body, geom = int(mujoco.mjtObj.mjOBJ_BODY), int(mujoco.mjtObj.mjOBJ_GEOM)
    assert objects("base") == [(body, m.body(b).id) for b in rs.base_collision_links]
    for leg in rs.legs:
        hips = (rs.hip_abduction_joint(leg), rs.hip_flexion_joint(leg))
        assert objects(f"{leg}_thigh") == [(body, m.body(robot.body_of_joint(j)).id) for j in hips]
        knee_body = m.body(robot.body_of_joint(rs.knee_joint(leg))).id
        on_knee = [g for g in range(m.ngeom) if m.geom_bodyid[g] == knee_body]
        shank = [g for g in on_knee if rs.foot_geom_keyword not in m.geom(g).name]
        assert len(shank) >= 1 and objects(f"{leg}_shank") == [(geom, g) for g in shank]
        if leg == rs.swing_leg:
            feet = [g for g in on_knee if rs.foot_geom_keyword in m.geom(g).name]
            assert len(feet) >= 1 and objects(f"{leg}_foot") == [(geom, g) for g in feet]
    assert groups["collision"] == [f"{leg}_{p}" for leg in rs.legs for p in ("thigh", "shank")] + [
        f"{rs.swing_leg}_foot"
    ]


def test_a_deferred_reset_is_the_constructor_reset():
    """``reset_now=False`` + ``reset(seed)`` (one build of the episodes) gives the default constructor's env."""
    from pedibench.core.errors import PedibenchError

    cfg = EnvConfig(num_envs=4)
    a = PedipulationEnv(cfg, seed=5)
    b = PedipulationEnv(cfg, reset_now=False)
    with pytest.raises(PedibenchError, match="before the first reset"):
        b.step(np.zeros((4, b.num_actions)))
    b.reset(5)
    np.testing.assert_array_equal(a.obs, b.obs)
    act = np.random.default_rng(0).normal(0, 0.3, (4, a.num_actions))
    np.testing.assert_array_equal(a.step(act)[0], b.step(act)[0])
    a.close()
    b.close()


def test_level_gate_counts_only_commands_of_the_current_level():
    from pedibench.learned.curriculum import REPLAY_LEVEL, Curriculum

    cfg = CurriculumConfig(min_commands=4, advance_below_m=0.05)
    cur = Curriculum(cfg, num_envs=6)
    rng = np.random.default_rng(0)
    cur.sample(rng, np.arange(6))
    cur.command_level[:] = [0, 0, 0, REPLAY_LEVEL, REPLAY_LEVEL, 0]
    err = np.array([0.01, 0.02, 0.03, 0.5, 0.5, 0.04])
    cur.finish_commands(err, np.array([True, True, True, True, True, False]))
    assert cur.finished_errors == [0.01, 0.02, 0.03]  # replayed and unfinished commands do not count
    info: dict = {}
    cur.update(info)
    assert cur.level == 0 and info == {"level": 0}  # 3 < min_commands: no decision yet
    cur.finish_commands(err, np.array([False] * 5 + [True]))
    cur.update(info)
    assert cur.level == 1 and info["command_end_err_m"] == pytest.approx(0.025, abs=1e-15)
    assert cur.finished_errors == []
    cur.finish_commands(np.full(6, 0.2), np.ones(6, bool))  # level-0 commands after the level-up
    assert cur.finished_errors == []


@pytest.mark.parametrize("robot_name", sorted(ROBOTS))
def test_the_env_builds_and_steps_for_every_robot(robot_name):
    """No robot-specific code in the training env: sizes from the spec, a zero action keeps a fresh stance."""
    from pedibench.robots.model import load_robot

    robot = load_robot(robot_name)
    env = PedipulationEnv(EnvConfig(num_envs=2, obs_noise=False), robot=robot, seed=0)
    n = robot.spec.n_joints
    assert (env.num_actions, env.num_obs) == (n, 12 + 3 * n)
    obs, reward, terminated, _, _ = env.step(np.zeros((2, n)))
    assert obs.shape == (2, env.num_obs) and np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))
    assert not terminated.any()
    env.close()


def test_the_swing_hip_point_matches_mujocos_body_position_and_velocity():
    """env._hip_xy_world (the hip_approach reward's point) against MuJoCo's own kinematics of the
    RF_HAA body, in a state with a spinning, moving base."""
    import mujoco
    from pedibench.learned.observations import quat_to_rotation_batch

    env = PedipulationEnv(EnvConfig(num_envs=2), seed=3)
    m = env.model
    env.state[:, env.x_angvel_base] = [[0.4, -0.3, 1.2], [-0.8, 0.2, -0.6]]
    env.state[:, env.x_linvel_world] = [[0.3, -0.1, 0.05], [0.0, 0.5, -0.1]]
    R = quat_to_rotation_batch(env.state[:, env.x_base_quat])
    hip_xy, hip_vel_xy = env._hip_xy_world(R, env.state[:, env.x_base_pos])
    d = mujoco.MjData(m)
    hip = m.body("RF_HAA_link").id
    for i in range(2):
        mujoco.mj_setState(m, d, env.state[i], mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(m, d)
        vel6 = np.zeros(6)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, hip, vel6, 0)  # at the body origin, world axes
        np.testing.assert_allclose(hip_xy[i], d.xpos[hip][:2], atol=1e-9)
        np.testing.assert_allclose(hip_vel_xy[i], vel6[3:5], atol=1e-9)
    env.close()


def test_base_force_is_off_by_default_and_draws_nothing():
    """Without base_force_max_n the new randomisation consumes no random numbers (older runs stay exact)."""
    a = PedipulationEnv(EnvConfig(num_envs=4), seed=5)
    b = PedipulationEnv(EnvConfig(num_envs=4, base_force_share=0.9), seed=5)  # share alone changes nothing
    assert not a.base_force_world.any()
    assert a.rng.bit_generator.state == b.rng.bit_generator.state
    np.testing.assert_array_equal(a.state, b.state)
    a.close()
    b.close()


def test_base_force_is_horizontal_bounded_and_pushes_the_base_its_way():
    cfg = EnvConfig(
        num_envs=8,
        base_force_max_n=150.0,
        base_force_share=1.0,
        obs_noise=False,
        push_max_lin_m_s=0.0,
        push_max_ang_rad_s=0.0,
        foot_force_max_n=0.0,
        init_joint_noise_rad=0.0,
        terrain=_flat(),
    )
    env = PedipulationEnv(cfg, seed=2)
    f = env.base_force_world.copy()
    assert np.all(f[:, 2] == 0) and np.all(np.linalg.norm(f, axis=1) <= 150.0) and np.linalg.norm(f, axis=1).min() > 0
    assert np.all((env.base_force_start_step >= 0) & (env.base_force_start_step < cfg.episode_steps // 2))
    free = PedipulationEnv(cfg, seed=2)
    free.base_force_world[:] = 0.0
    env.base_force_start_step[:] = 0
    for _ in range(10):  # 0.2 s, standing still with zero actions
        env.step(np.zeros((8, 12)))
        free.step(np.zeros((8, 12)))
    dxy = (env.state[:, env.x_base_pos] - free.state[:, free.x_base_pos])[:, :2]
    cos = np.sum(dxy * f[:, :2], axis=1) / (np.linalg.norm(dxy, axis=1) * np.linalg.norm(f[:, :2], axis=1))
    assert cos.min() > 0.9, cos  # the forced base moved along its force, relative to the same world without it
    env.close()
    free.close()


def test_a_snapshot_without_the_base_force_arrays_restores_with_no_force():
    env = PedipulationEnv(_busy_cfg(), seed=0)
    snap = env.snapshot()
    for k in ("base_force_world", "base_force_start_step"):  # written before they existed
        del snap["arrays"][k]
    again = PedipulationEnv(_busy_cfg(), seed=1)
    assert again.snapshot_mismatch(snap) == []
    again.restore(snap)
    np.testing.assert_array_equal(again.state, env.state)
    assert not again.base_force_world.any()
    env.close()
    again.close()


def _flat():
    from pedibench.sim.world import TerrainConfig

    return TerrainConfig(kind="flat")


def test_the_approach_speed_scales_the_hip_term_and_nothing_else():
    """EnvConfig.approach_speed_m_s (segment 5): same episodes, the hip term out of reach doubles at half v_ref."""
    from pedibench.learned.curriculum import CommandBox
    from pedibench.learned.rewards import REWARD_WEIGHTS

    w = tuple((REWARD_WEIGHTS | {"hip_approach": 5.0}).items())
    far = CurriculumConfig(start=CommandBox((1.6, -1.0, -0.3), (2.0, 1.0, 0.0)), start_box_share=1.0)  # out of reach
    cfgs = [EnvConfig(num_envs=8, reward_weights=w, curriculum=far, approach_speed_m_s=v) for v in (0.5, 0.25)]
    envs = [PedipulationEnv(c, seed=3) for c in cfgs]
    action = np.random.default_rng(0).normal(0, 0.3, (8, 12))
    terms = [e.step(action)[4]["terms"] for e in envs]
    for e in envs:
        e.close()
    for k in terms[0].keys() - {"hip_approach"}:
        np.testing.assert_array_equal(terms[0][k], terms[1][k], err_msg=k)
    slow, fast = terms[0]["hip_approach"], terms[1]["hip_approach"]
    assert not np.array_equal(slow, fast)  # some env is out of reach and moving, else the test says nothing
    np.testing.assert_allclose(fast, np.where(slow == 1.0, 1.0, np.clip(2 * slow, -1, 1)), atol=1e-12)


def test_the_heading_term_runs_alone_and_faces_the_robot_to_far_targets():
    """target_heading without hip_approach (segment 5b uses both): the env computes the hip point it needs."""
    from pedibench.learned.curriculum import CommandBox
    from pedibench.learned.rewards import REWARD_WEIGHTS

    w = tuple((REWARD_WEIGHTS | {"target_heading": 3.0}).items())
    ahead = CurriculumConfig(start=CommandBox((2.0, -0.05, -0.3), (2.2, 0.05, 0.0)), start_box_share=1.0)
    left = CurriculumConfig(start=CommandBox((-0.05, 1.4, -0.3), (0.05, 1.5, 0.0)), start_box_share=1.0)
    out = []
    for cur in (ahead, left):
        env = PedipulationEnv(EnvConfig(num_envs=4, reward_weights=w, curriculum=cur), seed=1)
        out.append(env.step(np.zeros((4, 12)))[4]["terms"])
        env.close()
    assert "hip_approach" not in out[0]
    np.testing.assert_allclose(out[0]["target_heading"], 1.0, atol=0.02)  # facing it: cos ~ 1
    np.testing.assert_allclose(out[1]["target_heading"], 0.0, atol=0.06)  # 90 deg to the left: cos ~ 0


def test_the_lateral_term_measures_the_sideways_base_speed_in_the_base_frame():
    """lateral_speed alone (the env computes the hip point it needs): the square of R^T v's y component
    where the target is out of reach, 0 where it is within."""
    from pedibench.learned.curriculum import CommandBox
    from pedibench.learned.observations import quat_to_rotation_batch
    from pedibench.learned.rewards import REWARD_WEIGHTS

    w = tuple((REWARD_WEIGHTS | {"lateral_speed": -20.0}).items())
    far = CurriculumConfig(start=CommandBox((-0.05, 1.4, -0.3), (0.05, 1.5, 0.0)), start_box_share=1.0)
    env = PedipulationEnv(EnvConfig(num_envs=4, reward_weights=w, curriculum=far), seed=1)
    for _ in range(3):  # let the dropped start stance move the base a little
        _, _, _, _, info = env.step(np.zeros((4, 12)))
    R = quat_to_rotation_batch(env.state[:, env.x_base_quat])
    v_base = np.einsum("nji,nj->ni", R, env.state[:, env.x_linvel_world])
    assert "hip_approach" not in info["terms"] and np.all(np.abs(v_base[:, 1]) > 1e-6)
    np.testing.assert_allclose(info["terms"]["lateral_speed"], v_base[:, 1] ** 2, rtol=1e-9, atol=1e-15)
    env.close()
    # a close target (the level-0 box, within the hip's 0.7 m): no penalty, though the base moves sideways
    env = PedipulationEnv(EnvConfig(num_envs=4, reward_weights=w, curriculum=CurriculumConfig(start_box_share=1.0)),
                          seed=1)  # fmt: skip
    for _ in range(3):
        _, _, _, _, info = env.step(np.zeros((4, 12)))
    R = quat_to_rotation_batch(env.state[:, env.x_base_quat])
    assert np.all(np.abs(np.einsum("nji,nj->ni", R, env.state[:, env.x_linvel_world])[:, 1]) > 1e-6)
    np.testing.assert_array_equal(info["terms"]["lateral_speed"], 0.0)
    env.close()
