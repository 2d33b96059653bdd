"""Tests of the high-gain observer (21)-(23) in both discretizations."""

import numpy as np
import pytest
from scipy.linalg import expm

from wmr_formation_ros.core.observer import HighGainObserver
from wmr_formation_ros.core.observer import zoh_matrices

GAMMA_1 = 2.0


def _signal(t):
    """Return the test output ``z(t) = (sin t, cos 2t)`` and its derivative."""
    return np.array([np.sin(t), np.cos(2 * t)]), np.array([np.cos(t), -2 * np.sin(2 * t)])


def _run(discretization, delta, dt, duration=12.0):
    """Feed ``z(t)`` to one observer; return times, rate estimates and true rates."""
    obs = HighGainObserver(1, delta, GAMMA_1, discretization, 'first_measurement')
    n = int(round(duration / dt))
    t = np.arange(n + 1) * dt
    est, true = np.empty((n + 1, 2)), np.empty((n + 1, 2))
    for k in range(n + 1):
        z, zd = _signal(t[k])
        est[k] = obs.update(z[None], dt if k else 0.0)[0]
        true[k] = zd
    return t, est, true


def _continuous_error_amplitude(delta, omega, amplitude=1.0):
    """
    Steady error amplitude of ``pi_2 / delta - z_dot`` for ``z = A sin(omega t)``.

    From (21)-(22): ``pi_2 / delta = s z / (delta^2 s^2 + gamma_1 delta s + 1)``.
    """
    s = 1j * omega
    return abs(amplitude * s * (1.0 / (delta ** 2 * s ** 2 + GAMMA_1 * delta * s + 1.0) - 1.0))


@pytest.mark.parametrize('discretization', ['exact', 'euler'])
def test_rate_estimate_converges_1ms(discretization):
    """At 1 ms the steady error matches the continuous observer and shrinks with delta."""
    errors = []
    for delta in (0.2, 0.04, 0.01):
        t, est, true = _run(discretization, delta, 1e-3, duration=8.0)
        steady = np.abs(est - true)[t > 4.0].max(axis=0)
        expected = [_continuous_error_amplitude(delta, omega) for omega in (1.0, 2.0)]
        # the discrete observer adds O(dt) to the continuous one's error
        np.testing.assert_allclose(steady, expected, rtol=0.06, atol=3e-3)
        errors.append(steady.max())
    assert errors[0] > 3.0 * errors[1] > 9.0 * errors[2]
    assert errors[2] < 0.1


@pytest.mark.parametrize('discretization', ['exact', 'euler'])
def test_rate_estimate_converges_20ms(discretization):
    """At the 20 ms control period the estimate converges and improves from 0.2 to 0.04."""
    errors = []
    for delta in (0.2, 0.04):
        t, est, true = _run(discretization, delta, 0.02)
        assert np.all(np.isfinite(est))
        errors.append(np.abs(est - true)[t > 6.0].max())
    assert errors[1] < 0.5 * errors[0]
    assert errors[1] < 0.35


def test_exact_at_20ms_delta_001_stays_bounded():
    """``exact`` at ``dt = 2 delta`` (where Euler is marginally unstable) stays bounded."""
    t, est, true = _run('exact', 0.01, 0.02)
    assert np.abs(est - true)[t > 6.0].max() < 1.0
    _, euler, _ = _run('euler', 0.01, 0.03, duration=3.0)
    assert np.abs(euler).max() > 1e3  # forward Euler diverges for dt > 2 delta


@pytest.mark.parametrize('gamma_1', [0.5, 2.0 - 1e-9, 2.0, 2.0 + 1e-9, 3.0, 8.0])
@pytest.mark.parametrize('dt', [1e-9, 1e-3, 0.02, 0.5])
def test_zoh_matrices_against_expm(gamma_1, dt):
    """``Phi = exp(A dt)`` and ``Gamma = int_0^dt exp(A s) ds B`` against scipy."""
    deltas = np.array([0.01, 0.04, 0.2])
    Phi, Gamma = zoh_matrices(deltas, np.full(3, gamma_1), dt)
    for i, delta in enumerate(deltas):
        A = np.array([[0.0, 1.0 / delta], [-1.0 / delta, -gamma_1 / delta]])
        B = np.array([0.0, 1.0 / delta])
        aug = np.zeros((3, 3))
        aug[:2, :2], aug[:2, 2] = A * dt, B * dt
        E = expm(aug)
        np.testing.assert_allclose(Phi[i], E[:2, :2], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(Gamma[i], E[:2, 2], rtol=1e-9, atol=1e-12)


def test_exact_update_is_zero_order_hold():
    """One ``exact`` update equals ``s_k = Phi s_{k-1} + Gamma z_k`` per robot and axis."""
    rng = np.random.default_rng(3)
    deltas = np.array([0.02, 0.04, 0.1])
    obs = HighGainObserver(3, deltas, GAMMA_1, 'exact', 'first_measurement')
    obs.update(rng.normal(size=(3, 2)), 0.0)
    obs.pi2[:] = rng.normal(size=(3, 2))
    pi1, pi2 = obs.pi1.copy(), obs.pi2.copy()
    z, dt = rng.normal(size=(3, 2)), 0.013
    rate = obs.update(z, dt)
    for i, delta in enumerate(deltas):
        A = np.array([[0.0, 1.0 / delta], [-1.0 / delta, -GAMMA_1 / delta]])
        aug = np.zeros((3, 3))
        aug[:2, :2], aug[:2, 2] = A * dt, np.array([0.0, 1.0 / delta]) * dt
        E = expm(aug)
        for axis in range(2):
            s = E[:2, :2] @ np.array([pi1[i, axis], pi2[i, axis]]) + E[:2, 2] * z[i, axis]
            np.testing.assert_allclose([obs.pi1[i, axis], obs.pi2[i, axis]], s, rtol=1e-10)
    np.testing.assert_allclose(rate, obs.pi2 / deltas[:, None], rtol=1e-14)


def test_euler_update_by_hand():
    """One ``euler`` update is forward Euler of (21)-(22)."""
    obs = HighGainObserver(1, 0.04, GAMMA_1, 'euler', 'first_measurement')
    obs.update(np.array([[1.0, 2.0]]), 0.0)
    obs.pi2[:] = [[0.3, -0.1]]
    z, dt = np.array([[1.5, 1.0]]), 0.02
    k = dt / 0.04
    pi1 = np.array([1.0, 2.0]) + k * np.array([0.3, -0.1])
    pi2 = np.array([0.3, -0.1]) + k * (-GAMMA_1 * np.array([0.3, -0.1]) - [1.0, 2.0] + z[0])
    rate = obs.update(z, dt)
    np.testing.assert_allclose(obs.pi1[0], pi1, rtol=1e-14)
    np.testing.assert_allclose(obs.pi2[0], pi2, rtol=1e-14)
    np.testing.assert_allclose(rate[0], pi2 / 0.04, rtol=1e-14)


@pytest.mark.parametrize('dt', [0.5, 5.0, 100.0])
def test_exact_is_stable_for_large_steps(dt):
    """For ``dt >> delta`` the exact update is a contraction and settles on a held ``z``."""
    Phi, _ = zoh_matrices(np.array([0.01]), np.array([GAMMA_1]), dt)
    assert np.max(np.abs(np.linalg.eigvals(Phi[0]))) < 1.0
    obs = HighGainObserver(1, 0.01, GAMMA_1, 'exact', 'zero')
    z = np.array([[3.0, -4.0]])
    for _ in range(20):
        rate = obs.update(z, dt)
        assert np.all(np.isfinite(rate))
    np.testing.assert_allclose(obs.pi1, z, atol=1e-9)
    np.testing.assert_allclose(rate, 0.0, atol=1e-6)


def test_initialization_modes():
    """``first_measurement`` starts on ``z(0)`` with no peaking; ``zero`` starts at 0 and peaks."""
    z = np.array([[5.0, -5.0]])
    first = HighGainObserver(1, 0.04, GAMMA_1, 'exact', 'first_measurement')
    zero = HighGainObserver(1, 0.04, GAMMA_1, 'exact', 'zero')
    np.testing.assert_array_equal(first.update(z, 0.02), 0.0)
    np.testing.assert_array_equal(first.pi1, z)
    np.testing.assert_array_equal(zero.update(z, 0.02), 0.0)
    np.testing.assert_array_equal(zero.pi1, 0.0)
    peak_first = max(np.abs(first.update(z, 0.02)).max() for _ in range(20))
    peak_zero = max(np.abs(zero.update(z, 0.02)).max() for _ in range(20))
    assert peak_first == 0.0
    assert peak_zero > 10.0


def test_velocity_limit_and_validation():
    """``velocity_limit`` clips each rate component; bad options are rejected."""
    obs = HighGainObserver(1, 0.04, GAMMA_1, 'exact', 'zero', velocity_limit=2.0)
    obs.update(np.array([[5.0, -5.0]]), 0.0)
    rates = [obs.update(np.array([[5.0, -5.0]]), 0.02) for _ in range(10)]
    assert max(np.abs(r).max() for r in rates) == pytest.approx(2.0)
    assert np.abs(obs.pi2 / 0.04).max() > 2.0  # the state itself is not clipped
    with pytest.raises(ValueError):
        HighGainObserver(1, 0.04, GAMMA_1, 'rk4')
    with pytest.raises(ValueError):
        HighGainObserver(1, 0.04, GAMMA_1, 'exact', 'warm')


def test_robots_are_independent_and_reset_masks():
    """Each robot has its own state; ``reset(mask)`` re-initializes only the masked robots."""
    obs = HighGainObserver(2, [0.04, 0.2], GAMMA_1, 'exact', 'first_measurement')
    single = [HighGainObserver(1, d, GAMMA_1, 'exact', 'first_measurement') for d in (0.04, 0.2)]
    for k in range(50):
        z = np.array([[np.sin(0.02 * k), 1.0], [2.0, np.cos(0.02 * k)]])
        rate = obs.update(z, 0.02 if k else 0.0)
        for i in range(2):
            np.testing.assert_array_equal(rate[i], single[i].update(z[i:i + 1],
                                                                    0.02 if k else 0.0)[0])
    before = obs.pi2.copy()
    obs.reset(np.array([[9.0, 9.0], [8.0, 8.0]]), np.array([True, False]))
    np.testing.assert_array_equal(obs.pi1[0], [9.0, 9.0])
    np.testing.assert_array_equal(obs.pi2[0], 0.0)
    np.testing.assert_array_equal(obs.pi2[1], before[1])
