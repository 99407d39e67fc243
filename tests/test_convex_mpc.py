"""Tests of the single-rigid-body convex MPC (``pedibench.baselines.convex_mpc``)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from pedibench.baselines.convex_mpc import (
    N_STATE,
    ConvexMpc,
    MpcConfig,
    MpcFailure,
    rpy_from_rotation,
    srb_state,
)

MASS = 52.13
INERTIA = np.array([[1.68, 0.009, 0.089], [0.009, 4.57, 0.0], [0.089, 0.0, 4.82]])
FEET = np.array([[0.36, 0.25, 0.0], [0.36, -0.25, 0.0], [-0.36, 0.25, 0.0], [-0.36, -0.25, 0.0]])
SOLVERS = ("daqp", "quadprog")  # proxqp fails some of these at its default iteration limit


def _problem(rng: np.random.Generator, n: int):
    """A perturbed standing state, a walking reference and a random contact schedule (>= 2 feet per step)."""
    com = np.array([0.0, 0.0, 0.48]) + rng.normal(0, 0.01, 3)
    x0 = srb_state(rng.normal(0, 0.05, 3), com, rng.normal(0, 0.2, 3), rng.normal(0, 0.2, 3))
    v = rng.uniform(-0.5, 0.5, 2)
    x_ref = np.tile(x0, (n, 1))
    x_ref[:, 0:2] = 0.0
    x_ref[:, 6:9] = 0.0
    x_ref[:, 9:11] = v
    x_ref[:, 11] = 0.0
    x_ref[:, 5] = 0.48
    for k in range(n):
        x_ref[k, 3:5] = com[:2] + v * 0.04 * (k + 1)
    feet = np.stack([FEET + rng.normal(0, 0.03, (4, 3)) - x_ref[k, 3:6] for k in range(n)])
    contact = rng.random((n, 4)) < 0.6
    for k in range(n):
        if contact[k].sum() < 2:
            contact[k, rng.choice(4, 2, replace=False)] = True
    return x0, x_ref, feet, contact


@pytest.mark.parametrize("solver", SOLVERS)
def test_forces_respect_friction_bounds_and_swing_legs(solver):
    cfg = MpcConfig(solver=solver)
    mpc = ConvexMpc(MASS, INERTIA, cfg)
    rng = np.random.default_rng(7)
    tol = 1e-5
    for _ in range(8):
        x0, x_ref, feet, contact = _problem(rng, cfg.horizon_steps)
        sol = mpc.solve(x0, x_ref, feet, contact)
        f = sol.forces_world_n
        assert f.shape == (cfg.horizon_steps, 4, 3)
        assert np.all(f[~contact] == 0.0)  # swing legs: exactly zero
        fc = f[contact]
        assert np.all(np.abs(fc[:, 0]) <= cfg.mu * fc[:, 2] + tol)
        assert np.all(np.abs(fc[:, 1]) <= cfg.mu * fc[:, 2] + tol)
        assert np.all(fc[:, 2] >= cfg.f_min_n - tol)
        assert np.all(fc[:, 2] <= cfg.f_max_n + tol)


def test_prediction_matches_a_step_by_step_rollout():
    """The condensed prediction equals rolling the discrete dynamics forward with the solved forces."""
    cfg = MpcConfig()
    mpc = ConvexMpc(MASS, INERTIA, cfg)
    x0, x_ref, feet, contact = _problem(np.random.default_rng(1), cfg.horizon_steps)
    sol = mpc.solve(x0, x_ref, feet, contact)
    x = x0.copy()
    for k in range(cfg.horizon_steps):
        A, B = mpc.discrete_dynamics(float(x_ref[k, 2]), feet[k])
        x = A @ x + B @ sol.forces_world_n[k].ravel()
        np.testing.assert_allclose(sol.predicted_states[k], x, atol=1e-9)


def test_discretisation_is_exact_zero_order_hold():
    mpc = ConvexMpc(MASS, INERTIA, MpcConfig(dt_s=0.05))
    yaw = 0.7
    A, B = mpc.discrete_dynamics(yaw, FEET - np.array([0, 0, 0.48]))
    # continuous matrices from the discrete ones at a tiny step, then the exact exponential
    small = ConvexMpc(MASS, INERTIA, MpcConfig(dt_s=1e-7))
    Ac_d, Bc_d = small.discrete_dynamics(yaw, FEET - np.array([0, 0, 0.48]))
    Ac, Bc = (Ac_d - np.eye(N_STATE)) / 1e-7, Bc_d / 1e-7
    nu = Bc.shape[1]
    M = np.zeros((N_STATE + nu, N_STATE + nu))
    M[:N_STATE, :N_STATE], M[:N_STATE, N_STATE:] = Ac, Bc
    E = scipy.linalg.expm(M * 0.05)
    np.testing.assert_allclose(A, E[:N_STATE, :N_STATE], atol=1e-5)
    np.testing.assert_allclose(B, E[:N_STATE, N_STATE:], atol=1e-5)


def test_standing_forces_carry_the_weight():
    cfg = MpcConfig()
    mpc = ConvexMpc(MASS, INERTIA, cfg)
    x0 = srb_state(np.zeros(3), np.array([0, 0, 0.48]), np.zeros(3), np.zeros(3))
    n = cfg.horizon_steps
    feet = np.tile(FEET - x0[3:6], (n, 1, 1))
    sol = mpc.solve(x0, np.tile(x0, (n, 1)), feet, np.ones((n, 4), bool))
    total = sol.forces_world_n.sum(axis=1)  # (n, 3)
    np.testing.assert_allclose(total[:, 2], MASS * 9.81, rtol=1e-3)
    assert np.abs(total[:, :2]).max() < 1.0
    assert np.abs(sol.predicted_states[:, 3:6] - x0[3:6]).max() < 1e-4


def test_three_legged_schedule_shifts_load_off_the_lifted_leg():
    cfg = MpcConfig()
    mpc = ConvexMpc(MASS, INERTIA, cfg)
    # CoM over the LF-LH-RH triangle: feasible to stand on three legs
    com = np.array([-0.12, 0.06, 0.48])
    x0 = srb_state(np.zeros(3), com, np.zeros(3), np.zeros(3))
    n = cfg.horizon_steps
    contact = np.ones((n, 4), bool)
    contact[:, 1] = False
    sol = mpc.solve(x0, np.tile(x0, (n, 1)), np.tile(FEET - com, (n, 1, 1)), contact)
    assert np.all(sol.forces_world_n[:, 1] == 0.0)
    np.testing.assert_allclose(sol.forces_world_n[0].sum(axis=0)[2], MASS * 9.81, rtol=1e-2)


def test_infeasible_problem_raises_mpc_failure_with_the_problem():
    cfg = MpcConfig(f_min_n=700.0, f_max_n=600.0)  # empty normal-force box
    mpc = ConvexMpc(MASS, INERTIA, cfg)
    x0, x_ref, feet, contact = _problem(np.random.default_rng(0), cfg.horizon_steps)
    with pytest.raises(MpcFailure) as exc:
        mpc.solve(x0, x_ref, feet, contact)
    assert exc.value.problem is not None and "P" in exc.value.problem


def test_bad_shapes_and_unknown_solver_are_refused():
    from pedibench.core.errors import UnknownNameError

    with pytest.raises(UnknownNameError):
        MpcConfig(solver="nope")
    mpc = ConvexMpc(MASS, INERTIA)
    x0 = srb_state(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError):
        mpc.solve(x0, np.zeros((3, 13)), np.zeros((3, 4, 3)), np.ones((3, 4), bool))


def test_rpy_round_trip():
    import pinocchio as pin

    rpy = np.array([0.1, -0.2, 2.5])
    np.testing.assert_allclose(rpy_from_rotation(pin.rpy.rpyToMatrix(*rpy)), rpy, atol=1e-12)


def test_closed_form_condensation_equals_the_step_by_step_products():
    """``solve`` condenses the horizon in closed form; the same P and q come from multiplying
    ``discrete_dynamics`` out step by step (the textbook condensation), on random schedules and yaws."""
    cfg = MpcConfig()
    mpc = ConvexMpc(MASS, INERTIA, cfg)
    rng = np.random.default_rng(3)
    N = cfg.horizon_steps
    for _ in range(5):
        x0, x_ref, feet, contact = _problem(rng, N)
        x_ref[:, 2] = rng.uniform(-np.pi, np.pi, N)  # the yaw sets each step's Rz
        mpc.solve(x0, x_ref, feet, contact)
        cols = [(k, i) for k in range(N) for i in range(4) if contact[k, i]]
        nu = 3 * len(cols)
        Sx, Su = np.zeros((N * N_STATE, N_STATE)), np.zeros((N * N_STATE, nu))
        prev_x, prev_u = np.eye(N_STATE), np.zeros((N_STATE, nu))
        for k in range(N):
            A, B = mpc.discrete_dynamics(float(x_ref[k, 2]), feet[k])
            prev_x, prev_u = A @ prev_x, A @ prev_u
            for j, (kk, i) in enumerate(cols):
                if kk == k:
                    prev_u[:, 3 * j : 3 * j + 3] += B[:, 3 * i : 3 * i + 3]
            Sx[k * N_STATE : (k + 1) * N_STATE], Su[k * N_STATE : (k + 1) * N_STATE] = prev_x, prev_u
        w = np.tile(cfg.state_weights, N)
        f_nom = np.zeros(nu)
        f_nom[2::3] = [MASS * x0[12] / contact[k].sum() for k, _ in cols]
        P = Su.T @ (Su * w[:, None]) + cfg.force_weight * np.eye(nu)
        q = (Su * w[:, None]).T @ (Sx @ x0 - x_ref.ravel()) - cfg.force_weight * f_nom
        prob = mpc.last_problem
        assert prob["cols"] == cols
        np.testing.assert_allclose(prob["P"], P, rtol=1e-12, atol=1e-12 * np.abs(P).max())
        np.testing.assert_allclose(prob["q"], q, rtol=1e-12, atol=1e-12 * np.abs(q).max())
