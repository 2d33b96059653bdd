"""Tests of the formation output (9), its Jacobian (10) and the terms of (12)."""

import numpy as np
import pytest

from wmr_formation_ros.core.formation import decoupling_matrix
from wmr_formation_ros.core.formation import drift
from wmr_formation_ros.core.formation import formation_rate_matrix
from wmr_formation_ros.core.formation import jacobian
from wmr_formation_ros.core.formation import output
from wmr_formation_ros.core.formation import output_rate
from wmr_formation_ros.core.model import G_matrix
from wmr_formation_ros.core.model import reduced_acceleration
from wmr_formation_ros.core.model import RobotParameters
from wmr_formation_ros.core.simulation import Scenario


@pytest.fixture(scope='module')
def robot():
    """Return the default robot parameters."""
    return RobotParameters.from_params(Scenario.load(1, 'default').simulator_params())


def _h(p, rho, theta):
    """Eq. (9) for one robot, written out independently of the core."""
    return np.array([p[0] + rho * np.cos(p[2] + theta), p[1] + rho * np.sin(p[2] + theta)])


# A smooth forward-moving trajectory given by its flat output (x(t), y(t)), with closed-form
# derivatives, and a time-varying formation vector (rho(t), theta(t)) (Assumption 2).

def _curve(t):
    """Return position and its first three derivatives of a test curve."""
    x = [1.0 + 0.7 * t + 0.3 * np.sin(1.3 * t), 0.7 + 0.39 * np.cos(1.3 * t),
         -0.507 * np.sin(1.3 * t), -0.6591 * np.cos(1.3 * t)]
    y = [-0.5 + 0.4 * np.cos(0.9 * t) + 0.2 * t, -0.36 * np.sin(0.9 * t) + 0.2,
         -0.324 * np.cos(0.9 * t), 0.2916 * np.sin(0.9 * t)]
    return np.array(x), np.array(y)


def _state(t):
    """Return pose ``p``, velocity ``v`` and ``v_dot`` of the unicycle on the test curve."""
    x, y = _curve(t)
    speed2 = x[1] ** 2 + y[1] ** 2
    speed = np.sqrt(speed2)
    cross = x[1] * y[2] - y[1] * x[2]
    dcross = x[1] * y[3] - y[1] * x[3]
    dot = x[1] * x[2] + y[1] * y[2]
    p = np.array([x[0], y[0], np.arctan2(y[1], x[1])])
    v = np.array([speed, cross / speed2])
    v_dot = np.array([dot / speed, (dcross * speed2 - 2.0 * cross * dot) / speed2 ** 2])
    return p, v, v_dot


def _formation(t):
    """Return ``(rho, rho_dot, rho_ddot)``, ``(theta, theta_dot, theta_ddot)``."""
    rho = (1.5 + 0.3 * np.sin(0.7 * t), 0.21 * np.cos(0.7 * t), -0.147 * np.sin(0.7 * t))
    theta = (-0.6 + 0.2 * np.cos(1.1 * t), -0.22 * np.sin(1.1 * t), -0.242 * np.cos(1.1 * t))
    return rho, theta


def test_output_by_hand():
    """Eq. (9) for a few poses and formation vectors, vectorized over robots."""
    rng = np.random.default_rng(1)
    p = rng.normal(size=(6, 3))
    rho, theta = rng.uniform(0.5, 3.0, 6), rng.uniform(-1.2, 1.2, 6)
    z = output(p, rho, theta)
    for i in range(6):
        np.testing.assert_allclose(z[i], _h(p[i], rho[i], theta[i]), rtol=1e-14, atol=1e-14)


def test_jacobian_against_finite_differences():
    """``J = (dh/dp) G`` (10) against central differences of ``h`` along ``G v``."""
    rng = np.random.default_rng(2)
    eps = 1e-6
    for _ in range(30):
        p = rng.uniform([-3, -3, -np.pi], [3, 3, np.pi])
        v = rng.normal(size=2)
        rho, theta = rng.uniform(0.5, 3.0), rng.uniform(-1.2, 1.2)
        step = G_matrix(p[None])[0] @ v
        fd = (_h(p + eps * step, rho, theta) - _h(p - eps * step, rho, theta)) / (2 * eps)
        J = jacobian(p[None], np.array([rho]), np.array([theta]))[0]
        np.testing.assert_allclose(J @ v, fd, atol=1e-8)
        # and column by column: dh/dp by differences, times G
        Jh = np.stack([(_h(p + eps * e, rho, theta) - _h(p - eps * e, rho, theta)) / (2 * eps)
                       for e in np.eye(3)], axis=1)
        np.testing.assert_allclose(J, Jh @ G_matrix(p[None])[0], atol=1e-8)


def test_jacobian_determinant():
    """``det J = rho cos(theta)`` for every pose."""
    rng = np.random.default_rng(3)
    p = rng.normal(size=(20, 3)) * 3
    rho, theta = rng.uniform(0.1, 4.0, 20), rng.uniform(-3.0, 3.0, 20)
    np.testing.assert_allclose(np.linalg.det(jacobian(p, rho, theta)), rho * np.cos(theta),
                               rtol=1e-12, atol=1e-13)


def test_formation_rate_matrix_against_finite_differences():
    """``R = dh/dq`` against central differences in ``rho`` and ``theta``."""
    p = np.array([0.4, -1.1, 0.8])
    rho, theta, eps = 2.0, -0.5, 1e-6
    R = formation_rate_matrix(p[None], np.array([rho]), np.array([theta]))[0]
    d_rho = (_h(p, rho + eps, theta) - _h(p, rho - eps, theta)) / (2 * eps)
    d_theta = (_h(p, rho, theta + eps) - _h(p, rho, theta - eps)) / (2 * eps)
    np.testing.assert_allclose(R, np.stack([d_rho, d_theta], axis=1), atol=1e-8)


@pytest.mark.parametrize('varying', [False, True])
def test_output_rate_along_trajectory(varying):
    """``z_dot = J v + R q_dot`` against central differences of ``z(t)``."""
    h = 1e-5
    for t in (0.3, 1.7, 4.2):
        def z(s):
            p, _, _ = _state(s)
            (rho, _, _), (theta, _, _) = _formation(s if varying else t)
            return _h(p, rho, theta)
        p, v, _ = _state(t)
        (rho, drho, _), (theta, dtheta, _) = _formation(t)
        if not varying:
            drho = dtheta = 0.0
        rate = output_rate(p[None], v[None], np.array([rho]), np.array([theta]),
                           np.array([drho]), np.array([dtheta]))[0]
        np.testing.assert_allclose(rate, (z(t + h) - z(t - h)) / (2 * h), atol=1e-8)


@pytest.mark.parametrize('varying', [False, True])
def test_drift_against_second_differences(varying):
    """
    ``z_ddot = drift + J v_dot`` against second differences of ``z(t)``.

    ``varying=False`` is ``L_f^2 h`` of (12) for a fixed formation; ``varying=True``
    adds the terms in ``rho_dot``, ``theta_dot`` and their derivatives.
    """
    h = 1e-3
    for t in (0.3, 1.7, 4.2):
        def z(s):
            p, _, _ = _state(s)
            (rho, _, _), (theta, _, _) = _formation(s if varying else t)
            return _h(p, rho, theta)
        fd = (z(t + h) - 2.0 * z(t) + z(t - h)) / h ** 2
        p, v, v_dot = _state(t)
        (rho, drho, ddrho), (theta, dtheta, ddtheta) = _formation(t)
        if not varying:
            drho = dtheta = ddrho = ddtheta = 0.0
        one = (np.array([rho]), np.array([theta]))
        a = drift(p[None], v[None], *one, np.array([drho]), np.array([dtheta]),
                  np.array([ddrho]), np.array([ddtheta]))[0]
        J = jacobian(p[None], *one)[0]
        np.testing.assert_allclose(a + J @ v_dot, fd, atol=2e-6)
        assert np.linalg.norm(a) > 1e-2  # the drift term is exercised, not zero


def test_drift_constant_formation_closed_form():
    """``L_f^2 h = phi_dot (-sin(phi) v1 - rho cos(psi) v2, cos(phi) v1 - rho sin(psi) v2)``."""
    rng = np.random.default_rng(4)
    p, v = rng.normal(size=(10, 3)), rng.normal(size=(10, 2))
    rho, theta = rng.uniform(0.5, 3, 10), rng.uniform(-1, 1, 10)
    psi = p[:, 2] + theta
    expected = v[:, 1:2] * np.stack([-np.sin(p[:, 2]) * v[:, 0] - rho * np.cos(psi) * v[:, 1],
                                     np.cos(p[:, 2]) * v[:, 0] - rho * np.sin(psi) * v[:, 1]], -1)
    np.testing.assert_allclose(drift(p, v, rho, theta), expected, rtol=1e-13, atol=1e-14)


def test_decoupling_matrix_against_finite_differences(robot):
    """``D = L_g L_f h`` (12) is ``d z_ddot / d u`` through the reduced dynamics (6)."""
    rng = np.random.default_rng(5)
    for _ in range(10):
        p, v = rng.normal(size=3), rng.normal(size=2)
        u0 = rng.uniform(-10, 10, 2)
        gen = rng.normal(size=2)
        rho, theta = np.array([rng.uniform(0.5, 3)]), np.array([rng.uniform(-1, 1)])
        J = jacobian(p[None], rho, theta)[0]

        def z_ddot(u):
            v_dot = reduced_acceleration(robot, v[None], u[None], gen[None])[0]
            return drift(p[None], v[None], rho, theta)[0] + J @ v_dot

        eps = 1e-3
        fd = np.stack([(z_ddot(u0 + eps * e) - z_ddot(u0 - eps * e)) / (2 * eps)
                       for e in np.eye(2)], axis=1)
        D = decoupling_matrix(J[None], robot)[0]
        np.testing.assert_allclose(D, fd, rtol=1e-7, atol=1e-9)
        expected_det = (robot.K1 ** 2 * rho[0] * np.cos(theta[0])
                        * np.linalg.det(robot.B_bar) / (robot.m * robot.inertia))
        assert np.linalg.det(D) == pytest.approx(expected_det, rel=1e-10)
