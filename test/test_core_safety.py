"""
The safety filter (core/safety.py, kernel.safety_robot): exact QP, rows, closed loop.

The filter must (1) leave a command that keeps every barrier row untouched bit for
bit, (2) solve its small QP exactly (checked against scipy's SLSQP, an independent
solver), (3) keep the voltage limit, and (4) in a closed loop with the plant keep two
robots that are driven to the same point at least ``min_distance`` apart, where the
law alone drives them together.
"""

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from wmr_formation_ros.core import kernel as K
from wmr_formation_ros.core.controllers import build_controller
from wmr_formation_ros.core.model import RobotParameters
from wmr_formation_ros.core.plant import PlantOptions, TeamPlant
from wmr_formation_ros.core.safety import (DEFAULTS, drift_row, NeighbourTracks, SafetyFilter,
                                           SafetyOptions)
from wmr_formation_ros.core.simulation import Scenario


def _options(**kw):
    params = dict(DEFAULTS, **{'safety.enabled': True})
    params.update({'safety.' + k: v for k, v in kw.items()})
    return SafetyOptions.from_params(params)


def test_qp_is_exact_against_an_independent_solver():
    """solve_qp2's optimum equals SLSQP's on random feasible 2-D problems."""
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(300):
        m = int(rng.integers(1, 9))
        G = rng.normal(size=(m, 2))
        x_feasible = rng.normal(size=2) * 2.0
        hv = G @ x_feasible - rng.uniform(0.0, 1.0, size=m)   # x_feasible satisfies every row
        da = np.zeros(2)
        assert K.solve_qp2(np.ascontiguousarray(G), hv, m, da)
        assert np.all(G @ da >= hv - 1e-7)
        ref = minimize(lambda x: x @ x, x_feasible, jac=lambda x: 2 * x, method='SLSQP',
                       constraints=[{'type': 'ineq', 'fun': lambda x: G @ x - hv,
                                     'jac': lambda x: G}], options={'ftol': 1e-12})
        assert ref.success
        assert da @ da <= ref.fun + 1e-6
        assert np.allclose(da, ref.x, atol=1e-4)
        checked += 1
    assert checked == 300


def test_infeasible_qp_is_reported():
    """Two opposite rows that exclude each other: no candidate, False."""
    G = np.array([[1.0, 0.0], [-1.0, 0.0]])
    hv = np.array([1.0, 1.0])    # x >= 1 and x <= -1
    assert not K.solve_qp2(G, hv, 2, np.zeros(2))


def _one_robot(scenario_params, pose, v_hat, u=(5.0, 5.0)):
    ctrl = build_controller(scenario_params, [1.5], [0.0])
    inp = np.zeros((1, K.N_IN))
    inp[0, 0:3] = pose
    out = np.zeros((1, K.N_OUT))
    out[0, K.O_U:K.O_U + 2] = u
    out[0, K.O_UCMD:K.O_UCMD + 2] = u
    out[0, K.O_V_HAT:K.O_V_HAT + 2] = v_hat
    ig = ctrl.table[0, K.G_IG00:K.G_IG11 + 1].reshape(2, 2)
    out[0, K.O_VDOT:K.O_VDOT + 2] = np.linalg.solve(ig, np.asarray(u, dtype=float))
    return ctrl, inp, out


@pytest.fixture(scope='module')
def params():
    sc = Scenario.load(1, 'corrected')
    return sc.follower_params(sc.robots[0])


def test_far_neighbour_leaves_the_command_bit_for_bit(params):
    """A neighbour at rest 4 m behind: the barrier row holds and u is not touched."""
    ctrl, inp, out = _one_robot(params, (0.0, 0.0, 0.0), (0.5, 0.0))
    before = out.copy()
    f = SafetyFilter(_options(), ctrl, 1)
    info = f.apply(inp, out, np.array([[[-4.0, 0.0, 0.0, 0.0]]]))
    assert info[0, K.I_STATUS] == K.SAFETY_INACTIVE
    assert np.array_equal(out, before)
    assert info[0, K.I_MARGIN] == pytest.approx(4.0 + 0.1 - (0.5 + 0.2))


def test_head_on_neighbour_is_braked_for_within_the_voltage_limit(params):
    """Driving at 1 m/s at a neighbour 0.9 m ahead: the row is met, |u| <= limit."""
    ctrl, inp, out = _one_robot(params, (0.0, 0.0, 0.0), (1.0, 0.0), u=(10.0, 10.0))
    opts = _options()
    f = SafetyFilter(opts, ctrl, 1)
    nb = np.array([[[1.0, 0.0, 0.0, 0.0]]])
    info = f.apply(inp, out, nb)
    lim = ctrl.table[0, K.G_VLIM]
    assert np.all(np.abs(out[0, K.O_U:K.O_U + 2]) <= lim)
    assert out[0, K.O_U] + out[0, K.O_U + 1] < 20.0   # less forward drive (it may turn)
    # the filtered command meets the barrier row, with the follower's model of v_dot
    if info[0, K.I_STATUS] == K.SAFETY_FILTERED:
        ig = ctrl.table[0, K.G_IG00:K.G_IG11 + 1].reshape(2, 2)
        emf1 = drift_row(ctrl.nominal)[0]
        vdot = np.linalg.solve(ig, out[0, K.O_U:K.O_U + 2]) - [emf1 * 1.0, 0.0]
        a_x = vdot[0]            # heading 0, v2 = 0: c_ddot = (v1_dot, l v2_dot)
        k = -1.0                 # unit normal from c_j = (1, 0) to c_i = (0.1, 0)
        h = 0.9 - (0.5 + 0.2)    # |c_i - c_j| - (D + 2 l)
        hd = k * 1.0             # closing at 1 m/s; no sideways motion: no curvature term
        assert k * a_x >= -opts.share * (2 * opts.rate * hd + opts.rate ** 2 * h) - 1e-6
    else:
        pytest.fail(f'the QP should be feasible here, status {info[0, K.I_STATUS]}')


def test_walls_push_back(params):
    """Heading at x_max at 1 m/s, 0.6 m from it: the filter brakes (wall row)."""
    ctrl, inp, out = _one_robot(params, (4.4, 0.0, 0.0), (1.0, 0.0), u=(10.0, 10.0))
    f = SafetyFilter(_options(arena=[-5.0, 5.0, -5.0, 5.0]), ctrl, 0)
    info = f.apply(inp, out, np.zeros((1, 0, 4)))
    assert info[0, K.I_STATUS] != K.SAFETY_INACTIVE
    assert info[0, K.I_WALL_MARGIN] == pytest.approx(5.0 - 4.5 - 0.35)
    assert out[0, K.O_U] < 10.0


def test_options_name_the_bad_parameter():
    """Validation errors name the parameter."""
    with pytest.raises(ValueError, match="'safety.lookahead'"):
        _options(lookahead=0.0)
    with pytest.raises(ValueError, match="'safety.arena'"):
        _options(arena=[1.0, 0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="'safety.share'"):
        _options(share=1.5)
    assert not SafetyOptions.from_params({}).enabled   # off unless asked for


def test_tracker_follows_a_constant_velocity():
    """The alpha-beta tracker's velocity converges to a neighbour's true one."""
    tracks = NeighbourTracks(1, _options())
    for k in range(200):
        t = 0.02 * k
        tracks.update(0, 0.3 * t, -0.2 * t, 0.0, t)
    assert tracks.points[0, 2:4] == pytest.approx([0.3, -0.2], abs=1e-3)
    out = tracks.predicted(0.02 * 199 + 0.1, np.empty((1, 4)))
    assert out[0, 0] == pytest.approx(0.3 * (0.02 * 199 + 0.1) + 0.1, abs=1e-3)


def _two_robots_to_one_point(params, enabled, seconds=12.0):
    """Two followers with the same slot (same z_d, rho, theta): the law alone collides."""
    rho, theta = np.array([1.0, 1.0]), np.array([0.0, 0.0])
    ctrl = build_controller(params, rho, theta)
    sim = dict(params)
    plant = TeamPlant(RobotParameters.from_params(sim), PlantOptions.from_params(sim),
                      np.array([[0.0, 1.5, -0.6], [0.0, -1.5, 0.6]]), 24.0)
    opts = _options(enabled=enabled)
    filt = SafetyFilter(opts, ctrl, 1)
    tracks = [NeighbourTracks(1, opts), NeighbourTracks(1, opts)]
    nb = np.zeros((2, 1, 4))
    z_d = np.array([3.0, 0.0])
    period = 0.02
    closest = math.inf
    peak_u = 0.0
    for k in range(int(seconds / period)):
        t = k * period
        pose = plant.p.copy()
        for i in range(2):
            other = pose[1 - i]
            tracks[i].update(0, other[0], other[1], other[2], t)
            tracks[i].predicted(t, nb[i])
        ctrl._input(pose, z_d, np.zeros(2), np.zeros(2), period if k else 0.0)
        ctrl.compute()
        filt.apply(ctrl.inputs, ctrl.outputs, nb)
        u = ctrl.outputs[:, K.O_U:K.O_U + 2].copy()
        peak_u = max(peak_u, float(np.max(np.abs(u))))
        plant.advance(u, period)
        closest = min(closest, float(np.linalg.norm(plant.p[0, :2] - plant.p[1, :2])))
    return closest, peak_u, ctrl.table[0, K.G_VLIM]


def test_closed_loop_keeps_two_robots_apart(params):
    """Driven to one point: without the filter they meet, with it they stay >= D apart."""
    closest_off, _, _ = _two_robots_to_one_point(params, enabled=False)
    closest_on, peak_u, lim = _two_robots_to_one_point(params, enabled=True)
    assert closest_off < 0.5 - 0.2              # the law alone drives them together (0.22 m)
    assert closest_on >= 0.5 - 0.01             # safety.min_distance, 1 cm of discretization
    assert peak_u <= lim


def test_tie_break_turns_right_and_never_loosens_the_row(params):
    """Head-on: with sidestep the filter turns the robot (to its right), without it not."""
    turns = {}
    for sidestep in (0.0, 1.0):
        ctrl, inp, out = _one_robot(params, (0.0, 0.0, 0.0), (1.0, 0.0), u=(10.0, 10.0))
        f = SafetyFilter(_options(sidestep=sidestep), ctrl, 1)
        info = f.apply(inp, out, np.array([[[1.0, 0.0, 0.0, 0.0]]]))
        assert info[0, K.I_STATUS] == K.SAFETY_FILTERED
        turns[sidestep] = out[0, K.O_U] - out[0, K.O_U + 1]   # right minus left wheel
    assert abs(turns[0.0]) < 1e-9           # symmetric: no preference, no turn
    assert turns[1.0] < -1.0                # left wheel faster: a turn to the right


def test_adaptation_pauses_after_a_filtered_period(params):
    """After a period the filter changed, the next control step leaves the weights alone."""
    ctrl = build_controller(params, [1.0], [0.0])
    filt = SafetyFilter(_options(), ctrl, 1)
    pose = np.array([[0.0, 0.0, 0.0]])
    z_d = np.array([3.0, 0.0])
    blocking = np.array([[[0.45, 0.0, 0.0, 0.0]]])     # a neighbour right in front
    free = np.array([[[-9.0, 0.0, 0.0, 0.0]]])
    for k in range(3):   # warm up with the neighbour far behind
        ctrl._input(pose, z_d, np.zeros(2), np.zeros(2), 0.02 if k else 0.0)
        ctrl.compute()
        filt.apply(ctrl.inputs, ctrl.outputs, free)
    w_before = ctrl.w.copy()
    ctrl._input(pose, z_d, np.zeros(2), np.zeros(2), 0.02)
    ctrl.compute()
    assert not np.array_equal(ctrl.w, w_before)        # the law adapts while unfiltered
    info = filt.apply(ctrl.inputs, ctrl.outputs, blocking)
    assert info[0, K.I_STATUS] != K.SAFETY_INACTIVE
    w_held = ctrl.w.copy()
    ctrl._input(pose, z_d, np.zeros(2), np.zeros(2), 0.02)
    ctrl.compute()
    assert np.array_equal(ctrl.w, w_held)              # held in the period after
