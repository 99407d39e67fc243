"""learned/distill.py: label conversion, the student fit, and a tiny DAgger run with resume."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest
from pedibench.learned import distill
from pedibench.learned.observations import obs_dim
from pedibench.learned.policy import NumpyPolicy

from pedibench.core.errors import PedibenchError
from pedibench.core.state import JointCommand

TINY = distill.DistillConfig(
    rounds=2,
    episodes_per_round=2,
    far_fraction=0.5,
    close_duration_s=1.16,  # 1 s prelude + 8 policy steps
    far_duration_s=1.16,
    beta_zero_round=2,  # round 1 mixes teacher and student (beta 0.5)
    epochs=2,
    batch_size=64,
)


@pytest.fixture(scope="module")
def roll():
    return distill.DaggerRollout()


def _teacher_state(roll):
    """A state after the prelude, the first teacher command there, and the sim."""
    from pedibench.baselines.mpc_wbc import make_mpc_wbc

    sim = roll.sim
    state = sim.reset(seed=3)
    for k in range(50):
        q, tau = roll.transition.at(k * 0.02)
        sim.apply(JointCommand(joint_pos_target_rad=q, torque_ff_nm=tau))
        sim.step(8)
    teacher = make_mpc_wbc(roll.robot)
    state = sim.state()
    teacher.reset(roll.robot, state)
    # a few torque steps: the joints move, so the kd * qd term matters (and the QP failures of the
    # first steps after the handover, answered by a PD safe hold, are over)
    for _ in range(12):
        cmd = teacher.compute(sim.state(), np.array([1.5, 0.4, -0.2]))
        sim.apply(cmd)
        sim.step(1)
    state = sim.state()
    return sim, state, teacher.compute(state, np.array([1.5, 0.4, -0.2]))


def test_label_reproduces_teacher_torque_in_the_simulator(roll):
    sim, state, cmd = _teacher_state(roll)
    assert cmd.joint_pos_target_rad is None  # mpc_wbc walks with torques only
    assert np.max(np.abs(state.joint_vel_rad_s)) > 0.01
    tau = distill.applied_torque_nm(cmd, state.joint_pos_rad, state.joint_vel_rad_s, roll.kp, roll.kd)
    a = distill.torque_to_action(
        tau, state.joint_pos_rad, state.joint_vel_rad_s, roll.default, roll.ff, roll.kp, roll.kd, roll.scale
    )
    q_t = roll.default + roll.scale * a
    pd = roll.kp * (q_t - state.joint_pos_rad) - roll.kd * state.joint_vel_rad_s + roll.ff
    np.testing.assert_allclose(pd, tau, rtol=0, atol=1e-9)
    # and the simulator's own drive, evaluated at this instant, produces the teacher's torque
    sim.apply(JointCommand(torque_ff_nm=cmd.torque_ff_nm))
    mujoco.mj_forward(sim.model, sim.data)
    tau_teacher_sim = sim.data.qfrc_actuator[6:18].copy()
    sim.apply(JointCommand(joint_pos_target_rad=q_t, torque_ff_nm=roll.ff))
    mujoco.mj_forward(sim.model, sim.data)
    np.testing.assert_allclose(sim.data.qfrc_actuator[6:18], tau_teacher_sim, rtol=0, atol=1e-9)


def test_applied_torque_of_a_pd_command_matches_the_simulator(roll):
    sim, state, _ = _teacher_state(roll)
    rng = np.random.default_rng(1)
    cmd = JointCommand(
        joint_pos_target_rad=state.joint_pos_rad + rng.uniform(-0.05, 0.05, 12),
        joint_vel_target_rad_s=rng.uniform(-1, 1, 12),
        torque_ff_nm=rng.uniform(-5, 5, 12),
    )
    tau = distill.applied_torque_nm(cmd, state.joint_pos_rad, state.joint_vel_rad_s, roll.kp, roll.kd)
    sim.apply(cmd)
    mujoco.mj_forward(sim.model, sim.data)
    np.testing.assert_allclose(sim.data.qfrc_actuator[6:18], tau, rtol=0, atol=1e-9)


def test_fit_decreases_mse_on_a_planted_linear_teacher(roll):
    rng = np.random.default_rng(0)
    obs = rng.normal(0.3, 2.0, (3000, obs_dim(12)))
    A = rng.normal(0, 0.1, (obs_dim(12), 12))
    labels = obs @ A
    cfg = dataclasses.replace(TINY, epochs=15, batch_size=128)
    pol, losses = distill.fit_student(obs, labels, roll.meta, cfg, seed=1)
    assert losses[-1] < 0.05 * losses[0]
    test = rng.normal(0.3, 2.0, (500, obs_dim(12)))
    rel = np.mean((pol(test) - test @ A) ** 2) / np.mean((test @ A) ** 2)
    assert rel < 0.05


def test_warm_start_keeps_the_function_under_a_new_normaliser(roll):
    rng = np.random.default_rng(2)
    obs = rng.normal(0.0, 1.0, (400, obs_dim(12)))
    first, _ = distill.fit_student(obs, rng.normal(size=(400, 12)), roll.meta, dataclasses.replace(TINY, epochs=1), 3)
    shifted = obs * 3.0 + 1.0  # other data: another mean and std
    again, losses = distill.fit_student(
        shifted, rng.normal(size=(400, 12)), roll.meta, dataclasses.replace(TINY, epochs=0), 4, init=first
    )
    assert losses == []
    assert not np.allclose(again.obs_mean, first.obs_mean)
    np.testing.assert_allclose(again(shifted), first(shifted), rtol=0, atol=1e-4)  # float32 layers


def test_tiny_dagger_writes_a_loadable_policy_and_resumes_bit_for_bit(tmp_path, roll):
    from pedibench.learned.controller import make_learned

    straight = distill.run(TINY, tmp_path / "a", log=lambda _: None)
    distill.run(dataclasses.replace(TINY, rounds=1), tmp_path / "b", log=lambda _: None)
    resumed = distill.run(TINY, tmp_path / "b", log=lambda _: None)
    with np.load(straight) as za, np.load(resumed) as zb:
        assert sorted(za.files) == sorted(zb.files)
        for k in za.files:
            assert np.array_equal(za[k], zb[k]), k
    for r in range(2):
        with np.load(tmp_path / "a" / f"data_{r:03d}.npz") as za, np.load(tmp_path / "b" / f"data_{r:03d}.npz") as zb:
            assert za["obs"].shape == (16, obs_dim(12))  # 2 episodes x 8 policy steps
            assert np.array_equal(za["obs"], zb["obs"]) and np.array_equal(za["labels"], zb["labels"])
    ctrl = make_learned(roll.robot, str(straight))
    assert ctrl.meta.raw["provenance"]["round"] == 1
    assert isinstance(ctrl.policy, NumpyPolicy)
    other = dataclasses.replace(TINY, epochs=3)
    with pytest.raises(PedibenchError, match="holds a run with config"):
        distill.run(other, tmp_path / "a", log=lambda _: None)


def test_the_benchmark_seed_is_refused():
    with pytest.raises(PedibenchError, match="seed 0"):
        dataclasses.replace(TINY, seed=0)
    with pytest.raises(PedibenchError, match="seed 0"):
        distill.evaluate_candidate("unused.npz", seeds=(0, 7))


def test_beta_schedule():
    cfg = dataclasses.replace(TINY, rounds=6, beta_zero_round=4)
    assert [cfg.beta(r) for r in range(6)] == [1.0, 0.75, 0.5, 0.25, 0.0, 0.0]


def test_teacher_at_policy_rate_and_widened_settings_label_an_episode():
    roll = distill.DaggerRollout(teacher_foot_fade_m=0.3, action_clip=8.0, teacher_at_policy_rate=True)
    assert roll.meta["action"]["clip"] == 8.0
    ep = roll.episode(np.array([1.2, -0.3, -0.2]), 1.5, 1.0, None, np.random.default_rng(0), seed=5)
    assert ep.obs.shape == (25, obs_dim(12)) and ep.labels.shape == (25, 12)
    assert not ep.fallen and ep.teacher_error is None and ep.teacher_share == 1.0
    assert np.max(np.abs(ep.labels)) <= 8.0


def test_bool_flags_parse_strictly():
    assert distill._parse_bool("true") is True and distill._parse_bool("0") is False
    with pytest.raises(Exception, match="expected true or false"):
        distill._parse_bool("maybe")


def test_select_applies_the_rule_and_copies_the_winner(tmp_path):
    import json

    def row(policy, close, far, close_falls, far_falls):
        exp = {"n": 10, "median_error_m": 0.0, "stance_kept_rate": 1.0, "walked_m_mean": 0.0}
        exp["rf_air_while_walking"] = 1.0
        return {
            "policy": str(policy),
            "seeds": [7, 8],
            "close_range_tracking": {**exp, "mean_error_m": close, "fall_rate": close_falls},
            "far_range_tracking": {**exp, "mean_error_m": far, "fall_rate": far_falls},
        }

    run = tmp_path / "checkpoints" / "distill" / "r"
    run.mkdir(parents=True)
    for r in range(3):
        (run / f"round_{r:03d}.npz").write_bytes(bytes([r]))
    rows = [
        row(run / "round_000.npz", 0.01, float("nan"), 0.0, 1.0),  # all far episodes fell: infinite
        row(run / "round_001.npz", 0.10, 0.10, 0.0, 0.0),  # 0.20
        row(run / "round_002.npz", 0.10, 0.10, 0.0, 0.0),  # 0.20: a tie, the later round wins
        row(tmp_path / "policy.npz", 0.0, 0.0, 0.0, 0.0),  # a reference, never selected
    ]
    scores = tmp_path / "scores.jsonl"
    scores.write_text("".join(json.dumps(r) + "\n" for r in rows))
    sel = distill.select(scores, tmp_path)
    assert sel["selected"].endswith("round_002.npz")
    assert (tmp_path / "distill.npz").read_bytes() == bytes([2])
    saved = json.loads((tmp_path / "selection.json").read_text())
    assert saved["candidates"][0]["score"] is None and len(saved["references_not_candidates"]) == 1
    assert saved["candidates"][1]["score"] == pytest.approx(0.20, abs=1e-12)


# ------------------------------------------------------------------ label filters and DART noise
def _record_apply(monkeypatch, sim):
    """Record every JointCommand the episode applies to ``sim`` (the executed actions)."""
    applied = []
    orig = sim.apply

    def apply(cmd):
        applied.append(cmd)
        return orig(cmd)

    monkeypatch.setattr(sim, "apply", apply)
    return applied


def test_dart_noise_perturbs_the_executed_action_and_not_the_label(monkeypatch):
    roll = distill.DaggerRollout(teacher_foot_fade_m=0.3, action_clip=8.0, teacher_at_policy_rate=True)
    applied = _record_apply(monkeypatch, roll.sim)
    target, sigma = np.array([0.6, -0.25, -0.25]), 0.2
    ep = roll.episode(target, 1.5, 1.0, None, np.random.default_rng(0), 5, sigma, np.random.default_rng(9))
    n_pre = 50
    executed = np.array([(c.joint_pos_target_rad - roll.default) / roll.scale for c in applied[n_pre:]])
    assert executed.shape == ep.labels.shape == (25, 12)
    np.testing.assert_allclose(executed, ep.executed, rtol=0, atol=1e-12)
    # the executed action is the clean label plus exactly the draws of noise_rng (no label clipped here)
    assert np.max(np.abs(ep.labels)) < 8.0 - 1.0
    noise = np.random.default_rng(9).normal(0.0, sigma, (25, 12))
    np.testing.assert_allclose(executed - ep.labels, noise, rtol=0, atol=1e-12)
    # the observation's last-action slot holds the executed (noisy) action, as in the student's own loop
    np.testing.assert_allclose(ep.obs[1:, -12:], executed[:-1], rtol=0, atol=1e-12)
    # without noise the executed action is the label
    clean = roll.episode(target, 1.5, 1.0, None, np.random.default_rng(0), 5)
    np.testing.assert_array_equal(clean.executed, clean.labels)
    # the labels are the teacher's on the visited (perturbed) states: same first label, then they differ
    np.testing.assert_array_equal(clean.labels[0], ep.labels[0])
    assert not np.allclose(clean.labels[5:], ep.labels[5:])


def test_failed_qp_labels_and_pre_fall_labels_are_masked(monkeypatch):
    from pedibench.baselines import mpc_wbc

    roll = distill.DaggerRollout(teacher_foot_fade_m=0.3, action_clip=8.0, teacher_at_policy_rate=True)
    orig = mpc_wbc.MpcWbcController.compute
    calls = {"n": 0}

    def flaky(self, state, target):  # every third teacher call reports a failed QP
        cmd = orig(self, state, target)
        calls["n"] += 1
        if calls["n"] % 3 == 0:
            cmd = dataclasses.replace(cmd, info=dict(cmd.info or {}, qp_failed=True))
        return cmd

    monkeypatch.setattr(mpc_wbc.MpcWbcController, "compute", flaky)
    ep = roll.episode(np.array([0.6, -0.25, -0.25]), 1.5, 1.0, None, np.random.default_rng(0), 5)
    assert ep.label_qp_failed.tolist() == [(k + 1) % 3 == 0 for k in range(25)]
    assert ep.teacher_qp_failed == 8 and not ep.fallen
    np.testing.assert_array_equal(ep.keep_mask(True, 0), ~ep.label_qp_failed)
    assert ep.keep_mask(False, 10).all()  # no fall: nothing cut
    # a fall: the last steps before it are cut
    fell = dataclasses.replace(ep, fallen=True)
    keep = fell.keep_mask(False, 10)
    assert keep[:15].all() and not keep[15:].any()
    assert not fell.keep_mask(False, 40).any()
    np.testing.assert_array_equal(fell.keep_mask(True, 10), keep & ~ep.label_qp_failed)


def test_run_fits_only_the_kept_samples(tmp_path, monkeypatch):
    seen = []
    orig = distill.fit_student

    def spy(obs, labels, *a, **k):
        seen.append(np.array(obs))
        return orig(obs, labels, *a, **k)

    monkeypatch.setattr(distill, "fit_student", spy)
    from pedibench.baselines import mpc_wbc

    orig_c = mpc_wbc.MpcWbcController.compute

    calls = {"n": 0}

    def flaky(self, state, target):  # every third teacher call (400 Hz here: 8 a label) reports a failed QP
        cmd = orig_c(self, state, target)
        calls["n"] += 1
        return dataclasses.replace(cmd, info=dict(cmd.info or {}, qp_failed=calls["n"] % 3 == 0))

    monkeypatch.setattr(mpc_wbc.MpcWbcController, "compute", flaky)
    cfg = dataclasses.replace(TINY, rounds=1, drop_failed_qp=True)
    distill.run(cfg, tmp_path, log=lambda _: None)
    with np.load(tmp_path / "data_000.npz") as z:
        keep, obs = z["keep"], z["obs"]
    assert 0 < keep.sum() < len(keep)  # some labels failed, some did not
    assert len(seen) == 1
    np.testing.assert_array_equal(seen[0], obs[keep])


def test_resume_is_bit_exact_with_filters_and_dart_noise(tmp_path):
    cfg = dataclasses.replace(TINY, drop_failed_qp=True, drop_before_fall_s=0.1, dart_noise_std=0.15)
    straight = distill.run(cfg, tmp_path / "a", log=lambda _: None)
    distill.run(dataclasses.replace(cfg, rounds=1), tmp_path / "b", log=lambda _: None)
    resumed = distill.run(cfg, tmp_path / "b", log=lambda _: None)
    with np.load(straight) as za, np.load(resumed) as zb:
        for k in za.files:
            assert np.array_equal(za[k], zb[k]), k
    with np.load(tmp_path / "a" / "data_001.npz") as za, np.load(tmp_path / "b" / "data_001.npz") as zb:
        for k in ("obs", "labels", "keep"):
            assert np.array_equal(za[k], zb[k]), k
    # the noise changed the rollouts: other data than the noiseless run's round 0
    plain = distill.run(dataclasses.replace(TINY, rounds=1), tmp_path / "c", log=lambda _: None)
    assert plain.exists()
    with np.load(tmp_path / "a" / "data_000.npz") as za, np.load(tmp_path / "c" / "data_000.npz") as zc:
        assert not np.array_equal(za["obs"], zc["obs"])
    with pytest.raises(PedibenchError, match="holds a run with config"):  # the new options are part of the config
        distill.run(dataclasses.replace(cfg, dart_noise_std=0.2), tmp_path / "a", log=lambda _: None)


def test_select_combines_score_files_and_candidate_folders(tmp_path):
    import json

    def row(policy, close):
        exp = {"n": 10, "median_error_m": 0.0, "stance_kept_rate": 1.0, "walked_m_mean": 0.0}
        exp["rf_air_while_walking"] = 1.0
        return {
            "policy": str(policy),
            "seeds": [7, 8],
            "close_range_tracking": {**exp, "mean_error_m": close, "fall_rate": 0.0},
            "far_range_tracking": {**exp, "mean_error_m": 0.1, "fall_rate": 0.0},
        }

    old, new = tmp_path / "checkpoints" / "distill" / "c", tmp_path / "candidates" / "dagger_f"
    for d in (old, new):
        d.mkdir(parents=True)
    (old / "round_008.npz").write_bytes(b"old")
    (new / "round_006.npz").write_bytes(b"new")
    a, b = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    a.write_text(json.dumps(row(old / "round_008.npz", 0.3)) + "\n" + json.dumps(row(tmp_path / "policy.npz", 0.0)))
    b.write_text(json.dumps(row(new / "round_006.npz", 0.2)) + "\n")
    only_old = distill.select(a, tmp_path, "checkpoints/distill/", "x.npz", "x.json")
    assert only_old["selected"].endswith("c/round_008.npz") and len(only_old["candidates"]) == 1
    both = distill.select([a, b], tmp_path, ("checkpoints/distill/", "candidates/dagger_"), "y.npz", "y.json")
    assert both["selected"].endswith("dagger_f/round_006.npz")
    assert (tmp_path / "y.npz").read_bytes() == b"new" and (tmp_path / "x.npz").read_bytes() == b"old"
    assert len(both["candidates"]) == 2 and len(both["references_not_candidates"]) == 1
    assert json.loads((tmp_path / "y.json").read_text())["selected"] == both["selected"]


def test_the_target_rule_counts_each_figure_in_multiples_of_its_issue_target():
    def row(close, far, close_falls, far_falls):
        exp = {"n": 10, "median_error_m": 0.0, "stance_kept_rate": 1.0, "walked_m_mean": 0.0}
        return {
            "close_range_tracking": {**exp, "mean_error_m": close, "fall_rate": close_falls},
            "far_range_tracking": {**exp, "mean_error_m": far, "fall_rate": far_falls},
        }

    # exactly on every target: 1 + 1 + (0 + 0.02) / 0.02
    assert distill.target_score(row(0.037, 0.08, 0.0, 0.02)) == pytest.approx(3.0, abs=1e-12)
    # the sum rule prefers a (0.35 vs 0.38); the target rule prefers b, 1 cm better close up
    a, b = row(0.05, 0.30, 0.0, 0.0), row(0.02, 0.34, 0.0, 0.0)
    assert distill.checkpoint_score(a) < distill.checkpoint_score(b)
    assert distill.target_score(b) < distill.target_score(a)
    assert distill.target_score(row(0.02, float("nan"), 0.0, 1.0)) == float("inf")
    with pytest.raises(distill.PedibenchError, match="unknown rule"):
        distill.select([], ".", rule="best")


def test_select_breaks_ties_by_the_trailing_iteration_of_any_file_name(tmp_path):
    import json

    exp = {"n": 10, "median_error_m": 0.0, "stance_kept_rate": 1.0, "walked_m_mean": 0.0, "rf_air_while_walking": 1.0}
    rows = []
    for name in ("seg4_it5600", "seg4b_it5800", "incumbent_it4400"):
        (tmp_path / f"{name}.npz").write_bytes(name.encode())
        rows.append({"policy": str(tmp_path / f"{name}.npz"), "seeds": [7, 8],
                     "close_range_tracking": {**exp, "mean_error_m": 0.02, "fall_rate": 0.0},
                     "far_range_tracking": {**exp, "mean_error_m": 0.2, "fall_rate": 0.0}})  # fmt: skip
    scores = tmp_path / "s.jsonl"
    scores.write_text("".join(json.dumps(r) + "\n" for r in rows))
    sel = distill.select(scores, tmp_path, ("seg4", "incumbent"), "w.npz", "w.json", rule="targets")
    assert sel["selected"].endswith("seg4b_it5800.npz") and "segment 4" in sel["rule"]


def _push_row(policy, close, far, push_falls, px_disp, seeds=(7, 8)):
    exp = {"n": 10, "median_error_m": 0.0, "stance_kept_rate": 1.0, "walked_m_mean": 0.0, "rf_air_while_walking": 1.0}
    return {
        "policy": str(policy),
        "seeds": list(seeds),
        "close_range_tracking": {**exp, "mean_error_m": close, "fall_rate": 0.0},
        "far_range_tracking": {**exp, "mean_error_m": far, "fall_rate": 0.0},
        "validation_push": {"n": 16, "fall_rate": push_falls, "mean_error_m": 0.02,
                            "px_displacement_m_mean": px_disp, "fallen_scenarios": []},
    }  # fmt: skip


def test_the_push_rule_adds_push_falls_and_the_x_displacement_in_multiples_of_their_targets():
    # on every target: 1 + 1 + (0 + 0 + 0.02) / 0.02 + 0.1 / 0.1
    assert distill.target_push_score(_push_row("p", 0.037, 0.08, 0.02, 0.1)) == pytest.approx(4.0, abs=1e-12)
    # no +x push stood: its falls are counted, the displacement adds nothing
    assert distill.target_push_score(_push_row("p", 0.037, 0.08, 0.125, float("nan"))) == pytest.approx(8.25, abs=1e-12)
    with pytest.raises(KeyError):
        distill.target_push_score(
            {k: v for k, v in _push_row("p", 0.037, 0.08, 0, 0.1).items() if k != "validation_push"}
        )


def test_select_averages_the_scores_of_a_policy_scored_on_several_seed_pairs(tmp_path):
    import json

    a, b = tmp_path / "seg5_it7400.npz", tmp_path / "seg5_it7600.npz"
    a.write_bytes(b"a")
    b.write_bytes(b"b")
    rows = [
        _push_row(a, 0.037, 0.08, 0.0, 0.05),  # 2.5
        _push_row(b, 0.037, 0.08, 0.0, 0.0),  # 2.0: b leads on seeds 7/8 ...
        _push_row(a, 0.037, 0.08, 0.0, 0.05, (9, 10)),  # 2.5
        _push_row(b, 0.037, 0.24, 0.0, 0.0, (9, 10)),  # 4.0: ... but over both pairs b has 3.0, a 2.5
    ]
    f = tmp_path / "final.jsonl"
    f.write_text("".join(json.dumps(r) + "\n" for r in rows))
    sel = distill.select(f, tmp_path, "seg5", "w.npz", "w.json", rule="targets_push")
    assert sel["selected"] == str(a) and len(sel["candidates"]) == 2
    by = {Path(c["policy"]).name: c for c in sel["candidates"]}
    assert by["seg5_it7600.npz"]["score"] == pytest.approx(3.0, abs=1e-12)
    pairs = by["seg5_it7600.npz"]["per_seed_pair"]
    assert [p["score"] for p in pairs] == pytest.approx([2.0, 4.0], abs=1e-12)
    assert [p["far_mean_error_m"] for p in pairs] == [0.08, 0.24] and by["seg5_it7600.npz"]["seeds"] == [
        (7, 8),
        (9, 10),
    ]
    assert pairs[0]["push"]["px_displacement_m_mean"] == 0.0 and "segment 5" in sel["rule"]
    # the same seeds twice (e.g. the stage-1 file and the finalists' file, which repeats its rows): refused
    with pytest.raises(distill.PedibenchError, match="twice on the same seeds"):
        distill.select([f, f], tmp_path, "seg5", "w.npz", "w.json", rule="targets_push")


def test_validation_pushes_refuse_the_benchmark_seed_and_push_in_eight_directions():
    from pedibench.harness.experiment import load_experiment

    with pytest.raises(distill.PedibenchError, match="seed 0"):
        distill.evaluate_pushes("unused.npz", seeds=(0, 7))
    exp = load_experiment(str(distill.VALIDATION_PUSH))
    forces = np.array([sc.base_force_n for sc in exp.scenarios])
    np.testing.assert_allclose(np.linalg.norm(forces, axis=1), 132.0, atol=1e-3)
    assert len({tuple(np.sign(f).tolist()) for f in forces}) == 8 and not forces[:, 2].any()
    assert exp.scenarios[0].name == distill.PUSH_AXIS_X and forces[0, 0] > 0


def test_validation_pushes_run_the_policy_and_report_the_x_displacement(tmp_path):
    """A shortened copy of the validation file (one target, +x and -x, 4 s): the figures come from real episodes."""
    text = distill.VALIDATION_PUSH.read_text().replace("duration_s = 6.0", "duration_s = 4.0")
    text = text.replace("n = 2", "n = 1").split('\n[[scenario]]\nname = "py"')[0]
    short = tmp_path / "push.toml"
    short.write_text(text)
    policy = Path(distill.__file__).with_name("policy.npz")
    out = distill.evaluate_pushes(policy, seeds=(7,), experiment=short)
    assert out["n"] == 2 and out["fall_rate"] == 0.0 and out["fallen_scenarios"] == []
    assert 0.0 < out["px_displacement_m_mean"] < 0.5 and out["mean_error_m"] < 0.2
