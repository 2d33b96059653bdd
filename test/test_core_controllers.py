"""Tests of the proposed law (13), (29)-(33) and the comparison law (60)-(61)."""

import numpy as np
import pytest

from wmr_formation_ros.core.controllers import build_controller
from wmr_formation_ros.core.controllers import ComparisonController
from wmr_formation_ros.core.controllers import ProposedController
from wmr_formation_ros.core.formation import drift
from wmr_formation_ros.core.formation import formation_rate_matrix
from wmr_formation_ros.core.formation import jacobian
from wmr_formation_ros.core.formation import output
from wmr_formation_ros.core.model import C_bar
from wmr_formation_ros.core.model import reduced_acceleration
from wmr_formation_ros.core.model import RobotParameters
from wmr_formation_ros.core.simulation import Scenario

KINDS = ('proposed', 'comparison')
RHO = np.array([1.5, 3.0, 1.5])
THETA = np.array([-np.pi / 4, -np.pi / 3, np.pi / 4])


@pytest.fixture(scope='module')
def params():
    """Return one follower's parameters of Scenario 1, corrected variant (paper input)."""
    return Scenario.load(1, 'corrected').follower_params('follower_1')


def _set_observer(ctrl, p, z_dot):
    """Put the observer of ``ctrl`` on ``z(p)`` with rate estimate ``z_dot`` (no transient)."""
    ctrl.observer.pi1[:] = output(p, ctrl.rho, ctrl.theta)
    ctrl.observer.pi2[:] = z_dot * ctrl.observer.delta[:, None]
    ctrl.observer.initialized[:] = True


def _random_state(rng, n=3):
    """Return random poses, velocities and a leader reference."""
    p = np.column_stack([rng.uniform(-3, 3, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    v = np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)])
    ref = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2)
    return p, v, ref


def test_build_controller_kinds(params):
    """``build_controller`` builds either law with its own gains; bad kinds are rejected."""
    proposed = build_controller(params, RHO, THETA)
    assert isinstance(proposed, ProposedController) and proposed.name == 'proposed'
    comparison = build_controller(params, RHO, THETA, 'comparison')
    assert isinstance(comparison, ComparisonController) and comparison.name == 'comparison'
    np.testing.assert_array_equal(proposed.observer.delta, params['proposed.delta'])
    np.testing.assert_array_equal(comparison.observer.delta, params['comparison.delta'])
    assert proposed.voltage_limit == comparison.voltage_limit == 24.0
    assert proposed.rbf.size == 13 and proposed.w.shape == (3, 2, 13)
    np.testing.assert_array_equal(proposed.gains.k_p, [10.0, 10.0])
    with pytest.raises(ValueError):
        build_controller(params, RHO, THETA, 'pid')
    with pytest.raises(ValueError, match='proposed.k_p'):
        build_controller(dict(params, **{'proposed.k_p': [-1.0, 10.0]}), RHO, THETA)


@pytest.mark.parametrize('varying', [False, True])
def test_proposed_feedback_linearization(params, varying):
    """
    With the exact model and exact velocity, (13) gives ``z_ddot = eta + L_q L_f h``.

    ``eta`` is recomputed from (29)-(30); the plant is the nominal reduced model (6)
    without friction or disturbance.  ``L_q L_f h = -J M_bar^-1 C_bar v`` (12) is the
    only term (13) leaves to the NN; at rest it vanishes and ``z_ddot = eta`` exactly.
    """
    robot = RobotParameters.from_params(params)
    rng = np.random.default_rng(5 + varying)
    for trial in range(5):
        ctrl = build_controller(params, RHO, THETA, 'proposed')
        g = ctrl.gains
        p, v, (z_d, z_d_dot, z_d_ddot) = _random_state(rng)
        if trial == 0:
            v[:] = 0.0
        q = rng.normal(scale=0.3, size=(3, 4)) if varying else np.zeros((3, 4))
        ctrl.formation_rates[:] = q
        J = jacobian(p, RHO, THETA)
        z_dot = np.einsum('nij,nj->ni', J, v) + np.einsum(
            'nij,nj->ni', formation_rate_matrix(p, RHO, THETA), q[:, :2])
        _set_observer(ctrl, p, z_dot)
        ctrl.w[:] = rng.normal(scale=0.5, size=ctrl.w.shape)
        ctrl.alpha[:] = rng.uniform(0.0, 1.0, (3, 2))
        w, alpha = ctrl.w.copy(), ctrl.alpha.copy()
        out = ctrl.step(p, z_d, z_d_dot, z_d_ddot, 0.0)
        np.testing.assert_allclose(out.v_hat, v, atol=1e-12)
        # (29)-(30) by hand
        e = output(p, RHO, THETA) - z_d
        e_dot = z_dot - z_d_dot
        ef = e_dot + g.lambda_p * np.tanh(e)
        xi = ctrl.rbf(np.concatenate([p, v], axis=1))
        nn = np.einsum('nkl,nl->nk', w, xi)
        eta = (z_d_ddot - g.k_p * ef - g.lambda_p * (1 - np.tanh(e) ** 2) * e_dot - nn
               - np.tanh(ef / g.eps_alpha) * alpha)
        np.testing.assert_allclose(out.error_signal, ef, atol=1e-12)
        np.testing.assert_allclose(out.e, e, atol=1e-12)
        # the true z_ddot under the commanded (unsaturated) voltages
        v_dot = reduced_acceleration(robot, v, out.u_commanded, np.zeros((3, 2)))
        z_ddot = (drift(p, v, RHO, THETA, q[:, 0], q[:, 1], q[:, 2], q[:, 3])
                  + np.einsum('nij,nj->ni', J, v_dot))
        lqlf = -np.einsum('nij,nj->ni', J, np.linalg.solve(
            robot.M_bar, np.einsum('nij,nj->ni', C_bar(robot, v), v)[..., None])[..., 0])
        scale = 1.0 + np.abs(eta).max()
        np.testing.assert_allclose(z_ddot - lqlf, eta, atol=1e-9 * scale)
        if trial == 0:
            np.testing.assert_allclose(z_ddot, eta, atol=1e-9 * scale)


def test_proposed_adaptive_laws_by_hand(params):
    """One step integrates (31) and (32) with forward Euler over ``dt``."""
    rng = np.random.default_rng(8)
    ctrl = build_controller(params, RHO, THETA, 'proposed')
    g = ctrl.gains
    p, v, ref = _random_state(rng)
    _set_observer(ctrl, p, np.einsum('nij,nj->ni', jacobian(p, RHO, THETA), v))
    ctrl.w[:] = rng.normal(size=ctrl.w.shape)
    ctrl.alpha[:] = rng.uniform(0.0, 1.0, (3, 2))
    w, alpha = ctrl.w.copy(), ctrl.alpha.copy()
    dt = 0.01
    out = ctrl.step(p, *ref, dt)
    ef = out.error_signal
    xi = ctrl.rbf(np.concatenate([p, out.v_hat], axis=1))
    H = np.tanh(ef / g.eps_alpha)
    w_new = w + dt * g.gamma_w[None, :, None] * (xi[:, None, :] * ef[:, :, None]
                                                 - g.sigma_w[None, :, None] * w)
    alpha_new = alpha + dt * g.gamma_alpha * (H * ef - g.omega * (alpha - g.alpha_m0))
    np.testing.assert_allclose(ctrl.w, w_new, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ctrl.alpha, alpha_new, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(out.w_norm, np.linalg.norm(w_new, axis=2), rtol=1e-12)
    np.testing.assert_allclose(out.alpha_m, alpha_new, rtol=1e-12)


@pytest.mark.parametrize('input_map', ['generalized', 'wheel'])
def test_comparison_law_by_hand(params, input_map):
    """Eqs. (60)-(61) with the observer's velocity estimate and either input map."""
    rng = np.random.default_rng(9)
    ctrl = build_controller(dict(params, **{'comparison.input_map': input_map}), RHO, THETA,
                            'comparison')
    g = ctrl.gains
    p, v, (z_d, z_d_dot, z_d_ddot) = _random_state(rng)
    J = jacobian(p, RHO, THETA)
    _set_observer(ctrl, p, np.einsum('nij,nj->ni', J, v))
    ctrl.w[:] = rng.normal(size=ctrl.w.shape)
    ctrl.alpha[:] = rng.uniform(0.0, 1.0, (3, 2))
    w, alpha = ctrl.w.copy(), ctrl.alpha.copy()
    out = ctrl.step(p, z_d, z_d_dot, z_d_ddot, 0.0)
    z1 = output(p, RHO, THETA) - z_d
    Jz1 = np.linalg.solve(J, z1[..., None])[..., 0]
    z2 = v - (-g.k_1 * Jz1)
    nn = np.einsum('nkl,nl->nk', w, ctrl.rbf(np.concatenate([p, v], axis=1)))
    nu = -Jz1 - g.k_2 * z2 + g.nn_sign * nn - np.tanh(z2 / g.eps_alpha) * alpha
    if input_map == 'generalized':
        b = params['robot.b']
        nu = np.column_stack([nu[:, 0] + nu[:, 1] / b, nu[:, 0] - nu[:, 1] / b])
    np.testing.assert_allclose(out.error_signal, z2, atol=1e-10)
    np.testing.assert_allclose(out.u_commanded, nu, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(out.u, np.clip(nu, -24.0, 24.0), rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize('kind', KINDS)
@pytest.mark.parametrize('dt', [1e-12, 1e-6, 0.02, 5.0, 1e3])
def test_voltage_limit_under_extreme_inputs(params, kind, dt):
    """Applied voltages are finite and within 24 V for huge errors and any step."""
    rng = np.random.default_rng(int(dt * 1e3) % 1000)
    ctrl = build_controller(params, RHO, THETA, kind)
    for k in range(20):
        scale = 1e6 if k % 2 else 1.0
        pose = rng.normal(scale=scale, size=(3, 3))
        out = ctrl.step(pose, rng.normal(scale=1e6, size=2), rng.normal(scale=1e3, size=2),
                        rng.normal(scale=1e3, size=2), dt if k else 0.0)
        assert np.all(np.isfinite(out.u))
        assert np.abs(out.u).max() <= 24.0
    assert np.abs(out.u).max() > 0.0


@pytest.mark.parametrize('kind', KINDS)
def test_nan_pose_gives_zero_voltage_for_that_robot_only(params, kind):
    """A NaN pose yields finite zero voltages for that robot; the others are unaffected."""
    rng = np.random.default_rng(10)
    a = build_controller(params, RHO, THETA, kind)
    b = build_controller(params, RHO, THETA, kind)
    for k in range(6):
        pose, _, ref = _random_state(rng)
        bad = pose.copy()
        if k == 3:
            bad[1, 0] = np.nan
        out_a = a.step(bad, *ref, 0.02 if k else 0.0)
        out_b = b.step(pose, *ref, 0.02 if k else 0.0)
        assert np.all(np.isfinite(out_a.u)) and np.abs(out_a.u).max() <= 24.0
        np.testing.assert_array_equal(out_a.u[[0, 2]], out_b.u[[0, 2]])
        if k == 3:
            np.testing.assert_array_equal(out_a.u[1], 0.0)


@pytest.mark.parametrize('kind', KINDS)
def test_non_finite_command_never_reaches_a_motor(params, kind):
    """A robot whose commanded voltage is infinite gets 0 V, not the saturation limit."""
    ctrl = build_controller(params, RHO[:2], THETA[:2], kind)
    pose = np.array([[0.0, 0.0, 0.1], [1.0, 2.0, 0.3]])
    ref = np.zeros(2), np.zeros(2), np.zeros(2)
    ctrl.step(pose, *ref, 0.0)
    ctrl.alpha[1] = [np.inf, 0.0]  # e.g. an adaptive estimate that overflowed
    with np.errstate(invalid='ignore'):
        out = ctrl.step(pose, np.ones(2), np.zeros(2), np.zeros(2), 0.02)
    assert not np.all(np.isfinite(out.u_commanded[1]))
    assert np.all(np.isfinite(out.u_commanded[0]))
    np.testing.assert_array_equal(out.u[1], 0.0)
    np.testing.assert_array_equal(out.u[0], np.clip(out.u_commanded[0], -24.0, 24.0))


@pytest.mark.parametrize('kind', KINDS)
def test_nan_pose_does_not_poison_controller_state(params, kind):
    """
    After one NaN measurement the robot's state stays finite and control resumes.

    A single corrupted pose (sensor glitch, bad message) must not disable a follower
    for the rest of the run.
    """
    rng = np.random.default_rng(11)
    ctrl = build_controller(params, RHO, THETA, kind)
    pose, _, ref = _random_state(rng)
    ctrl.step(pose, *ref, 0.0)
    bad = pose.copy()
    bad[1] = np.nan
    ctrl.step(bad, *ref, 0.02)
    out = None
    for _ in range(3):
        out = ctrl.step(pose, *ref, 0.02)
    assert np.all(np.isfinite(ctrl.heading))
    assert np.all(np.isfinite(ctrl.observer.pi1)) and np.all(np.isfinite(ctrl.observer.pi2))
    assert np.all(np.isfinite(ctrl.w)) and np.all(np.isfinite(ctrl.alpha))
    assert np.all(np.isfinite(out.u_commanded[1]))
    assert np.abs(out.u[1]).max() > 0.0


@pytest.mark.parametrize('kind', KINDS)
def test_invalid_input_leaves_state_untouched(params, kind):
    """A NaN pose freezes that robot's state bit for bit; a NaN reference freezes all."""
    rng = np.random.default_rng(13)
    ctrl = build_controller(params, RHO, THETA, kind)
    for k in range(3):
        pose, _, ref = _random_state(rng)
        ctrl.step(pose, *ref, 0.02 if k else 0.0)
    slots = ('pi1', 'pi2'), ('heading', 'w', 'alpha')

    def snapshot():
        return ([getattr(ctrl.observer, n).copy() for n in slots[0]]
                + [getattr(ctrl, n).copy() for n in slots[1]])

    before = snapshot()
    bad = pose.copy()
    bad[2, 2] = np.nan
    out = ctrl.step(bad, *ref, 0.02)
    after = snapshot()
    for old, new in zip(before, after):
        np.testing.assert_array_equal(new[2], old[2])
    assert any(np.any(new[0] != old[0]) for old, new in zip(before, after))
    np.testing.assert_array_equal(out.u[2], 0.0)
    before = snapshot()
    out = ctrl.step(pose, np.array([np.nan, 0.0]), *ref[1:], 0.02)
    np.testing.assert_array_equal(out.u, 0.0)
    for old, new in zip(before, snapshot()):
        np.testing.assert_array_equal(new, old)


@pytest.mark.parametrize('kind', KINDS)
def test_vectorized_equals_per_robot(params, kind):
    """A controller for N = 3 gives what three N = 1 controllers give (to 1e-12)."""
    rng = np.random.default_rng(12)
    team = build_controller(params, RHO, THETA, kind)
    single = [build_controller(params, RHO[i:i + 1], THETA[i:i + 1], kind) for i in range(3)]
    fields = ('u', 'u_commanded', 'z', 'e', 'z_dot_hat', 'v_hat', 'error_signal', 'w_norm',
              'alpha_m')
    pose = np.array([[-4.0, 2.0, 0.0], [-4.0, 4.0, 0.3], [-4.0, -2.0, -0.2]])
    for k in range(40):
        pose = pose + rng.normal(scale=0.02, size=(3, 3))
        ref = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2)
        dt = 0.0 if k == 0 else (0.02 if k % 3 else 0.013)
        out = team.step(pose, *ref, dt)
        for i in range(3):
            one = single[i].step(pose[i:i + 1], *ref, dt)
            for f in fields:
                np.testing.assert_allclose(getattr(out, f)[i], getattr(one, f)[0],
                                           rtol=1e-12, atol=1e-12, err_msg=f)


def test_heading_is_unwrapped(params):
    """A yaw jump of 2 pi between measurements is unwrapped, not seen as a fast turn."""
    ctrl = build_controller(params, RHO[:1], THETA[:1], 'proposed')
    ref = np.zeros(2), np.zeros(2), np.zeros(2)
    ctrl.step(np.array([[0.0, 0.0, np.pi - 0.01]]), *ref, 0.0)
    out = ctrl.step(np.array([[0.0, 0.0, -np.pi + 0.01]]), *ref, 0.02)
    assert ctrl.heading[0] == pytest.approx(np.pi + 0.01)
    assert np.abs(out.z_dot_hat).max() < 5.0
