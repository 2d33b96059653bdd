"""Tests of the robot model: reduced dynamics (6)-(7) against the full model (2)-(5)."""

import numpy as np
import pytest

from wmr_formation_ros.core.model import C_bar
from wmr_formation_ros.core.model import force_map_matrix
from wmr_formation_ros.core.model import full_model_acceleration
from wmr_formation_ros.core.model import G_matrix
from wmr_formation_ros.core.model import kinematics
from wmr_formation_ros.core.model import reduced_acceleration
from wmr_formation_ros.core.model import RobotParameters
from wmr_formation_ros.core.simulation import Scenario


@pytest.fixture(scope='module')
def robot():
    """Return the default (corrected) robot parameters of Scenario 1."""
    return RobotParameters.from_params(Scenario.load(1, 'default').simulator_params())


@pytest.fixture(scope='module')
def paper_robot():
    """Return the robot parameters exactly as printed (paper variant)."""
    return RobotParameters.from_params(Scenario.load(1, 'paper').simulator_params())


def _G_dot(p, v):
    """Return ``dG/dt`` for one robot, from ``phi_dot = v_2``."""
    phi, phid = p[2], v[1]
    return np.array([[-np.sin(phi) * phid, 0.0], [np.cos(phi) * phid, 0.0], [0.0, 0.0]])


def _A(p):
    """Return the nonholonomic constraint row ``A(p)`` of (3)."""
    return np.array([np.sin(p[2]), -np.cos(p[2]), 0.0])


def _random_case(rng):
    """Return a random pose, velocity, voltage, friction and disturbance."""
    p = rng.uniform([-5.0, -5.0, -np.pi], [5.0, 5.0, np.pi])
    v = rng.uniform(-2.0, 2.0, 2)
    u = rng.uniform(-24.0, 24.0, 2)
    F = rng.normal(scale=2.0, size=2)
    tau_d = rng.normal(scale=2.0, size=2)
    return p, v, u, F, tau_d


def _reduced_p_ddot(robot, force_map, p, v, u, F, tau_d):
    """Return ``p_ddot = G_dot v + G v_dot`` with ``v_dot`` from (6)."""
    gen = force_map_matrix(robot, force_map) @ (F + tau_d)
    v_dot = reduced_acceleration(robot, v[None], u[None], gen[None])[0]
    return _G_dot(p, v) @ v + G_matrix(p[None])[0] @ v_dot


def test_parameter_combinations_by_hand(robot):
    """Check m, I, K_1, K_2, M_bar, B_bar and X_T against the formulas below (3), (4), (7)."""
    r = robot
    assert r.m == pytest.approx(10.0 + 2 * 0.5)
    assert r.inertia == pytest.approx(3.0 + 2 * 0.006 + 10.0 * 0.1 ** 2 + 2 * 0.5 * 0.4 ** 2)
    assert r.K1 == pytest.approx(62.55 * 0.2639 / 1.6)
    assert r.K2 == pytest.approx(62.55 * 0.019 * r.K1)
    np.testing.assert_allclose(r.M_bar, np.diag([r.m, r.inertia]))
    np.testing.assert_allclose(r.B_bar, [[4.0, 4.0], [1.6, -1.6]])
    # K_2 B_bar X_T is the back-EMF part of C_bar in (7): diag(2 K_2 / r^2, 2 b^2 K_2 / r^2)
    np.testing.assert_allclose(r.K2 * r.B_bar @ r.X_T,
                               np.diag([2 * r.K2 / r.r ** 2, 2 * r.b ** 2 * r.K2 / r.r ** 2]),
                               rtol=1e-12, atol=1e-12)


def test_parameters_validation():
    """A missing or non-positive robot parameter is rejected by name."""
    params = Scenario.load(1, 'default').simulator_params()
    missing = {k: v for k, v in params.items() if k != 'robot.m_c'}
    with pytest.raises(KeyError, match='robot.m_c'):
        RobotParameters.from_params(missing)
    with pytest.raises(ValueError, match='robot.r'):
        RobotParameters.from_params(dict(params, **{'robot.r': -0.25}))


def test_reduced_matches_full_model_with_derived_map(robot):
    """``p_ddot`` of the constrained model (2)-(5) equals ``G_dot v + G v_dot`` of (6)."""
    rng = np.random.default_rng(11)
    for _ in range(50):
        p, v, u, F, tau_d = _random_case(rng)
        p_dot = kinematics(p[None], v[None])[0]
        full = full_model_acceleration(robot, p, p_dot, u, F, tau_d)
        reduced = _reduced_p_ddot(robot, 'derived', p, v, u, F, tau_d)
        np.testing.assert_allclose(reduced, full, rtol=1e-10, atol=1e-10 * np.abs(full).max())


def test_reduced_matches_full_model_paper_parameters(paper_robot):
    """The reduction holds for the printed parameters too (tiny K_tau)."""
    rng = np.random.default_rng(12)
    for _ in range(20):
        p, v, u, F, tau_d = _random_case(rng)
        p_dot = kinematics(p[None], v[None])[0]
        full = full_model_acceleration(paper_robot, p, p_dot, u, F, tau_d)
        reduced = _reduced_p_ddot(paper_robot, 'derived', p, v, u, F, tau_d)
        np.testing.assert_allclose(reduced, full, rtol=1e-10, atol=1e-10 * np.abs(full).max())


def test_reduced_velocity_terms_match_full_model(robot):
    """Without friction and disturbance the Coriolis/back-EMF terms of (7) match (2)."""
    rng = np.random.default_rng(13)
    zero = np.zeros(2)
    for _ in range(20):
        p, v, u, _, _ = _random_case(rng)
        p_dot = kinematics(p[None], v[None])[0]
        full = full_model_acceleration(robot, p, p_dot, u, zero, zero)
        v_dot = np.linalg.solve(robot.M_bar, robot.K1 * robot.B_bar @ u
                                - C_bar(robot, v[None])[0] @ v)
        reduced = _G_dot(p, v) @ v + G_matrix(p[None])[0] @ v_dot
        np.testing.assert_allclose(reduced, full, rtol=1e-10, atol=1e-12)


def test_full_model_acceleration_keeps_constraint(robot):
    """``A p_ddot + A_dot p_dot = 0``: the full model's acceleration keeps ``A p_dot = 0``."""
    rng = np.random.default_rng(14)
    for _ in range(20):
        p, v, u, F, tau_d = _random_case(rng)
        p_dot = kinematics(p[None], v[None])[0]
        p_ddot = full_model_acceleration(robot, p, p_dot, u, F, tau_d)
        A_dot = np.array([np.cos(p[2]), np.sin(p[2]), 0.0]) * p_dot[2]
        assert abs(_A(p) @ p_ddot + A_dot @ p_dot) < 1e-12 * (1.0 + np.abs(p_ddot).max())


def test_integrated_full_and_reduced_trajectories_agree(robot):
    """
    RK4 of (2)-(5) in ``(p, p_dot)`` and of (1), (6) in ``(p, v)`` give the same motion.

    Along the full-model trajectory ``A(p) p_dot`` stays zero.
    """
    rng = np.random.default_rng(15)
    u = np.array([6.0, -3.0])
    F, tau_d = rng.normal(size=2), rng.normal(size=2)
    gen = (robot.B_bar @ (F + tau_d))[None]
    p0, v0 = np.array([0.3, -0.2, 0.7]), np.array([0.4, -0.5])

    def full_rhs(s):
        return np.concatenate([s[3:], full_model_acceleration(robot, s[:3], s[3:], u, F, tau_d)])

    def reduced_rhs(s):
        p, v = s[None, :3], s[None, 3:]
        return np.concatenate([kinematics(p, v)[0],
                               reduced_acceleration(robot, v, u[None], gen)[0]])

    def rk4(f, s, h):
        k1 = f(s)
        k2 = f(s + 0.5 * h * k1)
        k3 = f(s + 0.5 * h * k2)
        k4 = f(s + h * k3)
        return s + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)

    full = np.concatenate([p0, kinematics(p0[None], v0[None])[0]])
    red = np.concatenate([p0, v0])
    h, worst = 1e-3, 0.0
    for _ in range(300):
        full, red = rk4(full_rhs, full, h), rk4(reduced_rhs, red, h)
        worst = max(worst, abs(_A(full[:3]) @ full[3:]))
    assert worst < 1e-9
    np.testing.assert_allclose(full[:3], red[:3], atol=1e-9)
    np.testing.assert_allclose(full[3:], kinematics(red[None, :3], red[None, 3:])[0], atol=1e-9)
    assert np.linalg.norm(red[3:] - v0) > 0.1  # the motion was not trivial


def test_printed_force_map_does_not_match_full_model(robot):
    """
    The printed ``B_bar^T`` map (and the identity) disagree with (2) in general.

    This documents why ``plant.force_map: derived`` is the default.
    """
    rng = np.random.default_rng(16)
    for force_map in ('printed', 'direct'):
        worst = 0.0
        for _ in range(20):
            p, v, u, F, tau_d = _random_case(rng)
            p_dot = kinematics(p[None], v[None])[0]
            full = full_model_acceleration(robot, p, p_dot, u, F, tau_d)
            reduced = _reduced_p_ddot(robot, force_map, p, v, u, F, tau_d)
            worst = max(worst, np.abs(reduced - full).max() / np.abs(full).max())
        assert worst > 1e-3, force_map
    # without friction and disturbance every map agrees (the maps differ only there)
    p, v, u, _, _ = _random_case(rng)
    zero = np.zeros(2)
    full = full_model_acceleration(robot, p, kinematics(p[None], v[None])[0], u, zero, zero)
    np.testing.assert_allclose(_reduced_p_ddot(robot, 'printed', p, v, u, zero, zero), full,
                               rtol=1e-10, atol=1e-12)


def test_force_map_matrix_values(robot):
    """``derived`` is ``B_bar``, ``printed`` its transpose, ``direct`` the identity."""
    np.testing.assert_array_equal(force_map_matrix(robot, 'derived'), robot.B_bar)
    np.testing.assert_array_equal(force_map_matrix(robot, 'printed'), robot.B_bar.T)
    np.testing.assert_array_equal(force_map_matrix(robot, 'direct'), np.eye(2))
    with pytest.raises(ValueError):
        force_map_matrix(robot, 'bogus')


def test_reduced_acceleration_is_vectorized(robot):
    """A batch of N robots gives row by row what N single-robot calls give."""
    rng = np.random.default_rng(17)
    v = rng.normal(size=(5, 2))
    u = rng.uniform(-24, 24, (5, 2))
    gen = rng.normal(size=(5, 2))
    batch = reduced_acceleration(robot, v, u, gen)
    for i in range(5):
        np.testing.assert_allclose(batch[i], reduced_acceleration(robot, v[i:i + 1],
                                                                  u[i:i + 1], gen[i:i + 1])[0],
                                   rtol=1e-14, atol=0.0)
