"""Vectorised pedipulation training env: N MuJoCo worlds stepped with ``mujoco.rollout``.

The model is the core's world (``pedibench.sim.world.build_world_spec``) at
dt = 0.005 s on the paper's rough terrain, plus contact sensors added here
(base, hips/thighs, shanks, swing foot against the ground) and one frame sensor
for the foot-force moment arm. ``mujoco.rollout`` only returns states and
sensor data, so everything the env needs is read from sensors.

One policy step = ``decimation`` (4) physics steps, one ``Rollout.rollout``
call over all N worlds on a persistent 2-thread pool.

This module is the training model: the world, the sensors, resets, stepping,
observations and rewards. The command curriculum (boxes, level gate, replay) is
``learned/curriculum.py``; terrain roughness, friction, foot force and pushes
are ``learned/randomisation.py``.

The env is numpy-only (no torch); ``learned/train.py`` wraps it for rsl_rl.
See learned/README.md for every difference from the paper.
"""

from __future__ import annotations

import dataclasses
import json
import math

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from pedibench.control.stance import three_leg_stance
from pedibench.control.stand import static_stance_torques
from pedibench.core.errors import PedibenchError
from pedibench.robots.model import RobotModel, load_robot
from pedibench.robots.spec import DEFAULT_ROBOT

from .curriculum import CommandBox, Curriculum, CurriculumConfig
from .env_config import SMOOTHNESS_TERMS, EnvConfig, EnvSnapshotError, with_defaults
from .observations import (
    build_observations,
    obs_dim,
    quat_to_rotation_batch,
    world_to_base_batch,
    yaw_rotation_batch,
)
from .randomisation import DomainRandomisation
from .rewards import reward_terms, total_reward
from .training_model import build_training_model, copy_model, swing_body_name, swing_hip_offset_base

# The config and the training model live in env_config.py and training_model.py; their names stay importable here.
__all__ = [
    "SMOOTHNESS_TERMS",
    "CommandBox",
    "CurriculumConfig",
    "EnvConfig",
    "EnvSnapshotError",
    "PedipulationEnv",
    "build_training_model",
    "swing_body_name",
]


class PedipulationEnv:
    """N pedipulation worlds; numpy in, numpy out.

    ``reset(seed)`` -> obs (N, num_obs); ``step(actions (N, num_actions))`` -> (obs, reward (N,),
    terminated (N,) bool, timed_out (N,) bool, info). Environments that end are
    reset inside ``step``; the returned obs is then the new episode's first one.

    The constructor draws the first episodes with ``seed`` (``reset(seed)``). A caller that
    resets right away (to set the randomisation scales first, or to seed its own generator)
    passes ``reset_now=False``, so the worlds are not reset twice; ``step`` then refuses to run
    before the first ``reset``.
    """

    def __init__(
        self,
        cfg: EnvConfig = EnvConfig(),  # noqa: B008 - frozen dataclass, safe as a default
        robot: RobotModel | None = None,
        seed: int = 0,
        *,
        reset_now: bool = True,
    ):
        self.cfg = cfg
        self.robot = robot or load_robot(DEFAULT_ROBOT)
        self.num_envs = cfg.num_envs
        self.num_actions = len(self.robot.joint_names)
        self.num_obs = obs_dim(self.robot.spec.n_joints)
        self.model, self.groups = build_training_model(self.robot, cfg)
        m = self.model
        self.models = [copy_model(m) for _ in range(self.num_envs)]
        self.datas = [mujoco.MjData(m) for _ in range(max(1, cfg.nthread))]
        self.pool = mj_rollout.Rollout(nthread=cfg.nthread)
        self.ground_geom = m.geom("ground").id
        self.nstate = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS.value)
        self.control_spec = mujoco.mjtState.mjSTATE_CTRL.value | mujoco.mjtState.mjSTATE_XFRC_APPLIED.value
        self.ncontrol = mujoco.mj_stateSize(m, self.control_spec)
        self.swing_body = m.body(swing_body_name(self.robot)).id
        self.hip_offset_base = swing_hip_offset_base(m, self.robot)
        self.base_body = int(m.jnt_bodyid[np.flatnonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_FREE)[0]])
        self.base_com_base = np.array(m.body_ipos[self.base_body], float)  # CoM in the base frame (constant)
        self._index_sensors()
        # Joint columns of the physics state (time, qpos, qvel), by name: observations are read from
        # the state after the last sub-step; sensors are evaluated before it, one sub-step (5 ms) stale.
        self.x_q = np.array([1 + m.jnt_qposadr[m.joint(n).id] for n in self.robot.joint_names])
        self.x_qd = np.array([1 + m.nq + m.jnt_dofadr[m.joint(n).id] for n in self.robot.joint_names])
        self.x_base_pos, self.x_base_quat = slice(1, 4), slice(4, 8)
        self.x_linvel_world, self.x_angvel_base = slice(1 + m.nq, 4 + m.nq), slice(4 + m.nq, 7 + m.nq)
        mujoco.mj_kinematics(m, self.datas[0])  # places the (static) ground geom for mj_rayHfield
        st = three_leg_stance(self.robot, cfg.stance_lift_m, cfg.stance_margin_m)
        self.stance = st
        self.default_joint_pos = st.joint_pos_rad.copy()
        self.weights = dict(cfg.reward_weights)
        # Gravity feed-forward of the three-leg stance: with it a zero action holds the stance
        # instead of sagging ~6 cm under kp = 400 (an exploration aid, not in the paper).
        self.torque_ff = (
            static_stance_torques(self.robot, st.q_pin, st.stance_legs)
            if cfg.stance_feedforward
            else np.zeros(self.num_actions)
        )
        self.pd_ids = np.array([m.actuator(f"pd_{n}").id for n in self.robot.joint_names])
        self.ff_ids = np.array([m.actuator(f"ff_{n}").id for n in self.robot.joint_names])
        N = self.num_envs
        self.state = np.zeros((N, self.nstate))
        self.control = np.zeros((N, cfg.decimation, self.ncontrol))
        self.state_out = np.zeros((N, cfg.decimation, self.nstate))
        self.sens_out = np.zeros((N, cfg.decimation, m.nsensordata))
        self.sens = np.zeros((N, m.nsensordata))
        self.episode_step = np.zeros(N, dtype=np.int64)
        self.last_action = np.zeros((N, self.num_actions))
        self.prev_joint_vel = np.zeros((N, self.num_actions))
        self.target_world = np.zeros((N, 3))
        self.frame_origin = np.zeros((N, 3))
        self.frame_yaw = np.zeros(N)
        self.penalty_scale = 1.0  # multiplies the smoothness penalties (SMOOTHNESS_TERMS); train.py ramps it
        self.hfield_id = m.hfield("terrain").id if m.nhfield else -1
        self.curriculum = Curriculum(cfg.curriculum, N)
        self.randomisation = DomainRandomisation(
            cfg, self.models, self.ground_geom, self.hfield_id, self.robot.spec.foot_probe_radius_m
        )
        self.episode_sums: dict[str, np.ndarray] = {k: np.zeros(N) for k in self.weights}
        self.obs = np.zeros((N, self.num_obs))  # the latest observations; valid after the first reset
        self._started = False  # a reset (or a restore) has drawn the episodes
        self.rng = np.random.default_rng(seed)
        if reset_now:
            self.reset(seed)

    # The curriculum's and the randomisation's evolving state, under the names train.py and the
    # snapshot use (``level`` and the scales are set by train.py's ramps and its resume).
    @property
    def level(self) -> int:
        return self.curriculum.level

    @level.setter
    def level(self, value: int) -> None:
        self.curriculum.level = value

    @property
    def command_level(self) -> np.ndarray:
        """(N,) level each world's command was drawn at; ``curriculum.REPLAY_LEVEL`` (-1): start-box replay."""
        return self.curriculum.command_level

    @property
    def push_scale(self) -> float:
        return self.randomisation.push_scale

    @push_scale.setter
    def push_scale(self, value: float) -> None:
        self.randomisation.push_scale = value

    @property
    def terrain_scale(self) -> float:
        return self.randomisation.terrain_scale

    @terrain_scale.setter
    def terrain_scale(self, value: float) -> None:
        self.randomisation.terrain_scale = value

    @property
    def env_terrain_scale(self) -> np.ndarray:
        return self.randomisation.env_terrain_scale

    @property
    def base_force_world(self) -> np.ndarray:
        """(N, 3) N, the constant base force of each world's episode (zero: none), from ``base_force_start_step``."""
        return self.randomisation.base_force_world

    @property
    def base_force_start_step(self) -> np.ndarray:
        return self.randomisation.base_force_start_step

    @property
    def foot_force_world(self) -> np.ndarray:
        """(N, 3) N, the constant force on each world's swing foot this episode."""
        return self.randomisation.foot_force_world

    # ------------------------------------------------------------------ set-up
    def _index_sensors(self) -> None:
        m = self.model

        def rng(name: str) -> slice:
            s = m.sensor(name)
            return slice(int(s.adr[0]), int(s.adr[0]) + int(s.dim[0]))

        # Only the sensors read below are indexed. The core model's base and joint sensors stay in the
        # model (observations come from the state): dropping them would change the sensor array and
        # with it the shape of every checkpoint's env snapshot.
        jn = self.robot.joint_names
        self.s_tau = np.array([m.sensor(f"tau_{n}").adr[0] for n in jn])
        swing_foot = self.robot.spec.foot_frames[self.robot.spec.swing_index]
        self.s_foot = rng(f"pos_{swing_foot}")
        self.s_swing_com = rng("swing_body_com")
        self.s_base_contact = np.array([m.sensor(n).adr[0] for n in self.groups["base"]])
        self.s_collision_groups = [
            np.array([m.sensor(n).adr[0] for n in self.groups[g]]) for g in self.groups["collision"] if self.groups[g]
        ]

    # ------------------------------------------------------------------ resets
    def reset(self, seed: int | None = None) -> np.ndarray:
        """Reset every environment; returns obs (N, num_obs)."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._reset_envs(np.arange(self.num_envs))
        self.obs = self.observe()
        self._started = True
        return self.obs

    def _reset_envs(self, ids: np.ndarray) -> None:
        if len(ids) == 0:
            return
        cfg, rng, st = self.cfg, self.rng, self.stance
        n = len(ids)
        yaw = rng.uniform(-math.pi, math.pi, n)
        xy = rng.uniform(-cfg.spawn_half_extent_m, cfg.spawn_half_extent_m, (n, 2))
        Rz = yaw_rotation_batch(yaw)
        feet_rel = np.vstack([st.stance_feet_world, st.swing_foot_world[None]]) - st.base_pos_world  # (n_legs, 3)
        feet_w = np.einsum("nij,kj->nki", Rz, feet_rel) + np.c_[xy, np.zeros(n)][:, None, :]
        rand = self.randomisation
        rand.set_terrain_scale(ids)
        ground = rand.ground_under_feet(self.datas[0], ids, feet_w[..., :2])  # (n, n_legs)
        # Each foot frame must stay at least as high above its ground as a stance foot above flat ground.
        foot_above_ground = st.stance_feet_world[0, 2]
        base_z = np.max(ground + foot_above_ground - feet_rel[:, 2], axis=1) + 0.005
        s = np.zeros((n, self.nstate))
        s[:, self.x_base_pos] = np.c_[xy, base_z]
        s[:, self.x_base_quat] = np.c_[np.cos(yaw / 2), np.zeros((n, 2)), np.sin(yaw / 2)]
        q0 = self.default_joint_pos + rng.uniform(
            -cfg.init_joint_noise_rad, cfg.init_joint_noise_rad, (n, self.num_actions)
        )
        s[:, self.x_q] = q0
        self.state[ids] = s
        self.episode_step[ids] = 0
        self.last_action[ids] = 0.0
        self.prev_joint_vel[ids] = 0.0
        self.frame_origin[ids] = np.c_[xy, base_z]
        self.frame_yaw[ids] = yaw
        rand.draw_friction(rng, ids)
        rand.draw_foot_force(rng, ids)
        rand.draw_base_force(rng, ids, cfg.episode_steps)
        self._sample_commands(ids)
        for term in self.episode_sums:
            self.episode_sums[term][ids] = 0.0
        # Sensor read-out of the fresh states: one forward pass per reset env.
        data = self.datas[0]
        for i in ids:
            mujoco.mj_setState(self.models[i], data, self.state[i], mujoco.mjtState.mjSTATE_FULLPHYSICS.value)
            mujoco.mj_forward(self.models[i], data)
            self.sens[i] = data.sensordata

    # Everything that evolves between resets; with the RNG state it makes a resume bit-exact.
    _SNAPSHOT_ARRAYS = (
        "state", "sens", "obs", "episode_step", "last_action", "prev_joint_vel", "target_world",
        "command_level", "frame_origin", "frame_yaw", "foot_force_world", "base_force_world", "base_force_start_step",
    )  # fmt: skip
    # Arrays added after checkpoints were committed: a snapshot without them held zeros (no base force).
    _SNAPSHOT_ARRAYS_SINCE = ("base_force_world", "base_force_start_step")

    def snapshot(self) -> dict:
        """Plain-data copy of the env's evolving state (see ``restore``)."""
        return {
            "num_envs": self.num_envs,
            "config": self.snapshot_config(),
            "arrays": {k: getattr(self, k).copy() for k in self._SNAPSHOT_ARRAYS},
            "episode_sums": {k: v.copy() for k, v in self.episode_sums.items()},
            "finished_errors": list(self.curriculum.finished_errors),
            "level": self.level,
            "scales": (self.push_scale, self.penalty_scale, self.terrain_scale),
            "env_terrain_scale": self.env_terrain_scale.copy(),
            "friction": self.randomisation.friction(),
            "rng": self.rng.bit_generator.state,
        }

    def snapshot_config(self) -> dict:
        """The config a snapshot is only valid for (JSON types; the thread count does not change results)."""
        cfg = json.loads(json.dumps(dataclasses.asdict(self.cfg), default=str))
        cfg.pop("nthread")
        return cfg

    def snapshot_mismatch(self, snap: dict) -> list[str]:
        """Why ``snap`` cannot be restored here (empty if it can): differing config fields or shapes."""
        why = [f"num_envs {snap['num_envs']} != {self.num_envs}"] if snap["num_envs"] != self.num_envs else []
        theirs, ours = with_defaults(snap.get("config", {})), self.snapshot_config()
        why += [f"config.{k}: {theirs.get(k)!r} != {ours[k]!r}" for k in ours if theirs.get(k) != ours[k]]
        for k in self._SNAPSHOT_ARRAYS:
            a = snap["arrays"].get(k)
            if a is None and k in self._SNAPSHOT_ARRAYS_SINCE:
                continue
            if a is None or np.shape(a) != getattr(self, k).shape:
                why.append(f"array {k}: shape {np.shape(a) if a is not None else None} != {getattr(self, k).shape}")
        if set(snap["episode_sums"]) != set(self.episode_sums):
            why.append(f"reward terms {sorted(snap['episode_sums'])} != {sorted(self.episode_sums)}")
        return why

    def restore(self, snap: dict) -> None:
        """Continue exactly where ``snapshot`` was taken; refuses a snapshot of another config."""
        why = self.snapshot_mismatch(snap)
        if why:
            raise EnvSnapshotError(why)
        for k in self._SNAPSHOT_ARRAYS:
            getattr(self, k)[...] = snap["arrays"].get(k, 0)  # only _SNAPSHOT_ARRAYS_SINCE may be missing
        for k, v in snap["episode_sums"].items():
            self.episode_sums[k][:] = v
        self.curriculum.finished_errors = list(snap["finished_errors"])
        self.level = int(snap["level"])
        self.push_scale, self.penalty_scale, self.terrain_scale = snap["scales"]
        self.env_terrain_scale[:] = np.nan  # rewrite every height field, whatever it holds now
        self.randomisation.set_terrain_scale(np.arange(self.num_envs), snap["env_terrain_scale"])
        self.randomisation.set_friction(snap["friction"])
        self.rng.bit_generator.state = snap["rng"]
        self._started = True

    def _sample_commands(self, ids: np.ndarray) -> None:
        """New foot targets for worlds ``ids``: the curriculum's control-frame commands, in the world frame."""
        p_c = self.curriculum.sample(self.rng, ids)
        R = yaw_rotation_batch(self.frame_yaw[ids])
        self.target_world[ids] = self.frame_origin[ids] + np.einsum("nij,nj->ni", R, p_c)

    # ---------------------------------------------------------------- stepping
    def _joint_targets(self, actions: np.ndarray) -> np.ndarray:
        return self.default_joint_pos + self.cfg.action_scale * actions

    def step(self, actions: np.ndarray):
        if not self._started:
            raise PedibenchError("PedipulationEnv.step before the first reset (built with reset_now=False)")
        cfg = self.cfg
        a = np.clip(np.asarray(actions, float), -cfg.action_clip, cfg.action_clip)
        ctrl = self.control
        ctrl[:, :, self.pd_ids] = self._joint_targets(a)[:, None, :]
        ctrl[:, :, self.ff_ids] = self.torque_ff  # constant stance gravity feed-forward (see README)
        # Constant foot force at the swing foot point, as a force + moment at the shank CoM (xfrc_applied).
        foot = self.sens[:, self.s_foot]
        com = self.sens[:, self.s_swing_com]
        off = self.model.nu + 6 * self.swing_body  # control layout: ctrl (nu), then xfrc_applied per body
        ctrl[:, :, off : off + 3] = self.foot_force_world[:, None, :]
        ctrl[:, :, off + 3 : off + 6] = np.cross(foot - com, self.foot_force_world)[:, None, :]
        if cfg.base_force_max_n > 0:
            # at the base origin (as base_disturbance applies it): force + moment about the base CoM
            f = self.randomisation.base_force_now(self.episode_step)
            origin_minus_com = -np.einsum(
                "nij,j->ni", quat_to_rotation_batch(self.state[:, self.x_base_quat]), self.base_com_base
            )
            off_b = self.model.nu + 6 * self.base_body
            ctrl[:, :, off_b : off_b + 3] = f[:, None, :]
            ctrl[:, :, off_b + 3 : off_b + 6] = np.cross(origin_minus_com, f)[:, None, :]
        self.randomisation.push(
            self.rng, self.state, self.episode_step, self.x_base_quat, self.x_linvel_world, self.x_angvel_base
        )
        # skip_checks path: all arrays are preallocated with the exact shapes rollout expects.
        self.pool.rollout_.rollout(
            self.models,
            self.datas,
            cfg.decimation,
            self.control_spec,
            self.state,
            None,
            ctrl,
            self.state_out,
            self.sens_out,
            None,
        )
        self.state[:] = self.state_out[:, -1]
        self.sens[:] = self.sens_out[:, -1]
        self.episode_step += 1

        # --- read-out
        sens, x = self.sens, self.state
        R = quat_to_rotation_batch(x[:, self.x_base_quat])
        base_pos = x[:, self.x_base_pos]
        qd = x[:, self.x_qd]
        tau = sens[:, self.s_tau]
        foot = sens[:, self.s_foot]  # one sub-step (5 ms) stale, like contacts: used for rewards only
        err = np.linalg.norm(foot - self.target_world, axis=1)
        any_sub = self.sens_out.max(axis=1)  # a contact in any of the physics sub-steps counts
        base_hit = any_sub[:, self.s_base_contact].sum(axis=1) > 0
        n_coll = sum((any_sub[:, g].sum(axis=1) > 0).astype(float) for g in self.s_collision_groups)
        tilted = R[:, 2, 2] < cfg.max_tilt_cos
        bad = ~np.all(np.isfinite(self.state), axis=1)
        terminated = base_hit | tilted | bad
        timed_out = (self.episode_step >= cfg.episode_steps) & ~terminated

        # the optional far-range terms (rewards.*_approach, target_heading, lateral_speed)
        approach, use_hip, use_heading, use_lateral = (
            k in self.weights for k in ("base_approach", "hip_approach", "target_heading", "lateral_speed")
        )
        hip = self._hip_xy_world(R, base_pos) if use_hip or use_heading or use_lateral else None
        terms = reward_terms(
            err,
            qd,
            self.prev_joint_vel,
            tau,
            a,
            self.last_action,
            n_coll,
            terminated,
            cfg.policy_dt_s,
            base_vel_xy_world=x[:, self.x_linvel_world][:, :2] if approach else None,
            base_to_target_xy_m=(self.target_world - base_pos)[:, :2] if approach or use_heading else None,
            hip_vel_xy_world=hip[1] if hip and use_hip else None,
            hip_to_target_xy_m=(self.target_world[:, :2] - hip[0]) if hip else None,
            approach_speed_m_s=cfg.approach_speed_m_s,
            base_heading_xy_world=R[:, :2, 0] if use_heading else None,
            # base-frame y of the world velocity: R[:, :, 1] . v
            base_vel_y_base_m_s=np.einsum("ni,ni->n", R[:, :, 1], x[:, self.x_linvel_world]) if use_lateral else None,
        )
        weights = self.effective_weights()
        reward = total_reward(terms, weights, cfg.policy_dt_s)
        for k, v in terms.items():
            self.episode_sums[k] += weights[k] * cfg.policy_dt_s * v
        self.prev_joint_vel = qd.copy()
        self.last_action = a

        # --- command bookkeeping: errors at the end of each command period feed the curriculum
        period = int(round(cfg.command_resample_s / cfg.policy_dt_s))
        resample = (self.episode_step % period == 0) & ~terminated
        self.curriculum.finish_commands(err, resample)
        info: dict = {"err_m": err, "terms": terms, "base_pos": base_pos}
        done = terminated | timed_out
        done_ids = np.flatnonzero(done)
        info["episode"] = {k: v[done_ids].copy() for k, v in self.episode_sums.items()}
        info["episode_len"] = self.episode_step[done_ids].copy()
        again = np.flatnonzero(resample & ~done)
        if len(again):
            self._sample_commands(again)
        self._reset_envs(done_ids)
        self.curriculum.update(info)
        self.obs = self.observe()
        return self.obs, reward, terminated, timed_out, info

    def _hip_xy_world(self, R: np.ndarray, base_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The swing hip's horizontal position and velocity, world frame: v_base + R (w_base x r_hip)."""
        r_world = R @ self.hip_offset_base
        w_cross_r = np.einsum("nij,nj->ni", R, np.cross(self.state[:, self.x_angvel_base], self.hip_offset_base))
        return (base_pos + r_world)[:, :2], (self.state[:, self.x_linvel_world] + w_cross_r)[:, :2]

    def effective_weights(self) -> dict[str, float]:
        """Reward weights with the smoothness penalties multiplied by ``penalty_scale``."""
        return {k: w * (self.penalty_scale if k in SMOOTHNESS_TERMS else 1.0) for k, w in self.weights.items()}

    def observe(self) -> np.ndarray:
        x = self.state
        R = quat_to_rotation_batch(x[:, self.x_base_quat])
        cmd_b = world_to_base_batch(self.target_world, x[:, self.x_base_pos], R)
        return build_observations(
            np.einsum("nji,nj->ni", R, x[:, self.x_linvel_world]),
            x[:, self.x_angvel_base],  # free-joint angular velocity is in the base frame
            -R[:, 2, :],  # R^T (0, 0, -1)
            x[:, self.x_q],
            x[:, self.x_qd],
            cmd_b,
            self.last_action,
            self.default_joint_pos,
            noise_rng=self.rng if self.cfg.obs_noise else None,
        )

    def close(self) -> None:
        if self.pool is not None:
            self.pool.close()
            self.pool = None
