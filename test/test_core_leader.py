"""Tests of the virtual leaders (Assumption 1): open-loop WMR, epitrochoid (59) and others."""

import numpy as np
import pytest

from wmr_formation_ros.core.leader import build_leader
from wmr_formation_ros.core.leader import EpitrochoidLeader
from wmr_formation_ros.core.leader import FigureEightLeader
from wmr_formation_ros.core.leader import LineLeader
from wmr_formation_ros.core.leader import OpenLoopWMRLeader
from wmr_formation_ros.core.leader import Reference
from wmr_formation_ros.core.model import C_bar
from wmr_formation_ros.core.model import RobotParameters
from wmr_formation_ros.core.simulation import Scenario


def _open_loop(variant='default'):
    """Return Scenario 1's leader as configured, and its parameters."""
    params = Scenario.load(1, variant).leader_params()
    return build_leader(params), params


def _curves():
    """Return the analytic leaders under test (Scenario 2's epitrochoid first)."""
    scenario_2 = build_leader(Scenario.load(2, 'default').leader_params())
    return [scenario_2,
            EpitrochoidLeader([1.0, -2.0], [3.0, 0.5], 0.3, harmonic=3.0),
            FigureEightLeader([0.5, 0.5], 4.0, 0.2),
            LineLeader([1.0, 2.0], 2.5, 0.7)]


def test_build_leader_types():
    """Each scenario builds the leader its file names; an unknown type is rejected."""
    assert isinstance(_open_loop()[0], OpenLoopWMRLeader)
    leader = _curves()[0]
    assert isinstance(leader, EpitrochoidLeader)
    assert (leader.R0, leader.R1, leader.omega, leader.k) == (6.0, 1.0, 0.05, 4.0)
    np.testing.assert_array_equal(leader.center, [2.5, 0.0])
    with pytest.raises(ValueError):
        build_leader({'leader.type': 'spiral'})


def test_open_loop_leader_reaches_closed_form_steady_state():
    """After integrating (1), (6) the leader's speed equals ``steady_state_velocity()``."""
    leader, params = _open_loop()
    robot = RobotParameters.from_params(params)
    v_ss = leader.steady_state_velocity()
    leader.reference(3.0)  # time constants are m r^2 / (2 K_2) ~ 0.03 s and ~ 0.05 s
    np.testing.assert_allclose(leader.v[0], v_ss, rtol=1e-9)
    # the fixed point solves C_bar(v) v = K_1 B_bar u of (6) with v_dot = 0
    u = np.asarray(params['leader.u_ad'], dtype=float)
    np.testing.assert_allclose(C_bar(robot, v_ss[None])[0] @ v_ss, robot.K1 * robot.B_bar @ u,
                               rtol=1e-12)


def test_open_loop_leader_hand_formula():
    """
    ``v_1 ~ r (u_1 + u_2) / (2 n K_b)`` and ``v_2 ~ r (u_1 - u_2) / (2 b n K_b)``.

    The formulas neglect the ``m_c d`` coupling of (7): about 0.3 % on ``v_2`` with the
    default parameters (with the printed, weak actuator the coupling is not negligible).
    """
    leader, params = _open_loop('default')
    r, n, K_b, b = (params[f'robot.{k}'] for k in ('r', 'n', 'K_b', 'b'))
    u1, u2 = params['leader.u_ad']
    v1, v2 = leader.steady_state_velocity()
    assert v1 == pytest.approx(r * (u1 + u2) / (2 * n * K_b), rel=1e-3)
    assert v2 == pytest.approx(r * (u1 - u2) / (2 * b * n * K_b), rel=1e-2)
    assert v1 == pytest.approx(0.1998, abs=1e-3)  # 0.2 m/s forward, turning clockwise
    assert v2 < 0.0


def test_open_loop_leader_reference_is_consistent():
    """During the transient ``p_dot`` and ``p_ddot`` match differences of the integrated pose."""
    leader, _ = _open_loop()
    h = 1e-3
    refs = [leader.reference(t) for t in (0.05 - h, 0.05, 0.05 + h)]
    mid = refs[1]
    assert mid.t == 0.05
    p_fd = (refs[2].p - refs[0].p) / (2 * h)
    pd_fd = (refs[2].p_dot - refs[0].p_dot) / (2 * h)
    np.testing.assert_allclose(mid.p_dot, p_fd, rtol=1e-4, atol=1e-8)
    np.testing.assert_allclose(mid.p_ddot, pd_fd, rtol=1e-3, atol=1e-6)
    assert np.linalg.norm(mid.p_ddot[:2]) > 0.5  # still accelerating: a real check
    phi = mid.p[2]
    assert abs(np.sin(phi) * mid.p_dot[0] - np.cos(phi) * mid.p_dot[1]) < 1e-15
    with pytest.raises(ValueError):
        leader.reference(0.0)
    leader.reset()
    np.testing.assert_array_equal(leader.reference(0.0).p, [0.0, 0.0, 0.0])


def test_open_loop_leader_step_independence():
    """Asking for the reference on a coarse or a fine grid gives the same pose."""
    coarse, _ = _open_loop()
    fine, _ = _open_loop()
    for t in np.arange(1, 11) * 0.1:
        fine.reference(t)
    np.testing.assert_allclose(coarse.reference(1.0).p, fine.reference(1.0).p, atol=1e-12)


@pytest.mark.parametrize('index', range(4))
def test_curve_derivatives_against_finite_differences(index):
    """``derivatives(t)`` (position and three derivatives) against central differences."""
    leader = _curves()[index]
    h = 1e-4
    for t in (0.0, 3.7, 21.0, 60.0):
        now, ahead, behind = (leader.derivatives(s) for s in (t, t + h, t - h))
        for order in range(1, 4):
            fd = (ahead[order - 1] - behind[order - 1]) / (2 * h)
            scale = 1.0 + np.abs(now[order]).max()
            np.testing.assert_allclose(now[order], fd, atol=1e-6 * scale)


@pytest.mark.parametrize('index', range(4))
def test_curve_reference_heading_and_constraint(index):
    """``phi`` is the tangent, ``A(p_d) p_d_dot = 0``, and ``phi_dot``/``phi_ddot`` are right."""
    leader = _curves()[index]
    h = 1e-4
    for t in (0.0, 3.7, 21.0, 60.0):
        ref, ahead, behind = (leader.reference(s) for s in (t, t + h, t - h))
        phi = ref.p[2]
        assert abs(np.sin(phi) * ref.p_dot[0] - np.cos(phi) * ref.p_dot[1]) < 1e-12
        assert np.cos(phi) * ref.p_dot[0] + np.sin(phi) * ref.p_dot[1] > 0.0  # forward
        dphi = np.angle(np.exp(1j * (ahead.p[2] - behind.p[2])))
        assert ref.p_dot[2] == pytest.approx(dphi / (2 * h), abs=1e-6)
        assert ref.p_ddot[2] == pytest.approx((ahead.p_dot[2] - behind.p_dot[2]) / (2 * h),
                                              abs=1e-6)
        np.testing.assert_allclose(ref.p_dot[:2], (ahead.p[:2] - behind.p[:2]) / (2 * h),
                                   atol=1e-6)
        np.testing.assert_allclose(ref.p_ddot[:2], (ahead.p_dot[:2] - behind.p_dot[:2]) / (2 * h),
                                   atol=1e-6)


def test_epitrochoid_closed_form():
    """Eq. (59): ``x = x_g + R_0 cos(w t) + R_1 cos(4 w t)``, ``y`` likewise with sin."""
    leader = _curves()[0]
    for t in (0.0, 10.0, 77.7):
        w = 0.05
        x = 2.5 + 6.0 * np.cos(w * t) + 1.0 * np.cos(4 * w * t)
        y = 0.0 + 6.0 * np.sin(w * t) + 1.0 * np.sin(4 * w * t)
        np.testing.assert_allclose(leader.reference(t).z, [x, y], rtol=1e-14, atol=1e-14)


def test_line_and_figure_eight_closed_form():
    """The line moves at constant speed along its heading; the figure eight is Gerono's."""
    line = LineLeader([1.0, 2.0], 2.5, 0.7)
    ref = line.reference(4.0)
    np.testing.assert_allclose(ref.p, [1.0 + 2.8 * np.cos(2.5), 2.0 + 2.8 * np.sin(2.5), 2.5],
                               atol=1e-14)
    np.testing.assert_allclose(ref.p_dot, [0.7 * np.cos(2.5), 0.7 * np.sin(2.5), 0.0],
                               atol=1e-14)
    np.testing.assert_array_equal(ref.p_ddot, 0.0)
    eight = FigureEightLeader([0.5, 0.5], 4.0, 0.2)
    t = 3.0
    np.testing.assert_allclose(eight.reference(t).z,
                               [0.5 + 4.0 * np.sin(0.2 * t), 0.5 + 2.0 * np.sin(0.4 * t)],
                               atol=1e-14)


def test_reference_extrapolate():
    """``extrapolate`` is exact for a line and third-order accurate for a curve."""
    line = LineLeader([1.0, 2.0], -0.4, 1.3)
    ref = line.reference(2.0)
    later = ref.extrapolate(2.5)
    assert later.t == 2.5
    np.testing.assert_allclose(later.p, line.reference(2.5).p, atol=1e-13)
    leader = _curves()[1]
    ref = leader.reference(1.0)
    errors = [np.abs(ref.extrapolate(1.0 + h).p - leader.reference(1.0 + h).p).max()
              for h in (0.1, 0.05)]
    assert 6.0 < errors[0] / errors[1] < 10.0
    by_hand = Reference(0.0, np.array([1.0, 2.0, 0.5]), np.array([0.1, -0.2, 0.3]),
                        np.array([2.0, 4.0, -1.0]))
    out = by_hand.extrapolate(0.5)
    np.testing.assert_allclose(out.p, [1.0 + 0.05 + 0.25, 2.0 - 0.1 + 0.5, 0.5 + 0.15 - 0.125])
    np.testing.assert_allclose(out.p_dot, [1.1, 1.8, -0.2])
    out.p_ddot[0] = 99.0
    assert by_hand.p_ddot[0] == 2.0  # no aliasing of the original
