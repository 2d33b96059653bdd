"""
One compiled step: the control laws (21)-(24), (29)-(33), (60)-(61) and the plant (1), (6)-(7).

Every function here works on one robot at a time with scalar arithmetic, over
per-robot arrays: row ``i`` of the gain table, of the state and of the outputs
belongs to robot ``i``.  Nothing couples two robots (the leader is exogenous), so
a team, K candidate gain sets of a team, or a Monte-Carlo population all run as
one batch of robots with their own gains, and a batch equals its separate runs
bit for bit.

The same Python source is compiled with numba (``cache=True``: compiled once per
machine, loaded from the on-disk cache afterwards) and is used by the ROS nodes
(one robot per step) and by the offline simulator (all robots, all steps in one
call, robots in parallel over the cores).  Without numba every function still
runs as plain Python (slow, but correct); the nodes then use the vectorized numpy
reference of :mod:`.controllers` instead (``compiled=False``).

Three back-ends run this source, chosen once at import (``BACKEND``):

``'aot'``
    the ahead-of-time compiled extension ``_kernel_aot`` (built by
    :mod:`.aot` from this file with numba's ``pycc``; ``make venv`` builds it).  It
    needs neither numba nor a compiler at run time, so a node neither imports numba
    (0.5-0.7 s, ~65 MiB per process) nor loads a cache.  It is used only when it was
    built from this very source (a hash of this file is compiled into it); otherwise
    it is ignored with a warning.  It has no parallel batch: :data:`run_batch`
    compiles the parallel variant with numba on first use (tools only).
``'jit'``
    numba, ``cache=True`` (compiled once per machine, then loaded from the cache).
``'python'``
    no compiler: every function runs as plain Python (slow but correct); the nodes
    use the vectorized numpy reference of :mod:`.controllers` instead.

``WMR_FORMATION_NO_AOT=1`` skips the extension, ``WMR_FORMATION_NO_NUMBA=1`` skips
both compiled back-ends.

Gain table columns (``G_*``) and accumulator columns (``A_*``) are the contract
between :mod:`.controllers`, :mod:`.batch` and this module.
"""

import hashlib
import math
import os
import types
import warnings

import numpy as np

numba = None        # the numba module once :func:`jit` has imported it

# ---- gain table: one row per robot -------------------------------------------------------
(G_LAW, G_DELTA, G_GAMMA1, G_KP1, G_KP2, G_LP1, G_LP2, G_K1, G_K2, G_GW1, G_GW2, G_SW1, G_SW2,
 G_GA, G_OM1, G_OM2, G_EPS1, G_EPS2, G_AM01, G_AM02, G_VLIM, G_OBS_VLIM, G_OBS_EULER,
 G_OBS_ZERO_INIT, G_NN_SIGN, G_GENERALIZED, G_B, G_IG00, G_IG01, G_IG10, G_IG11) = range(31)
N_GAINS = 31
LAW_PROPOSED, LAW_COMPARISON = 0, 1

# ---- network input (rbf.input) -------------------------------------------------------------
INPUT_PAPER = 0   # x_hat = (x, y, phi, v1_hat, v2_hat), world-frame output, as printed
INPUT_BODY = 1    # x_hat = (v1_hat, v2_hat), output expressed in the body frame (notes item 15)
INPUT_DIMENSIONS = {INPUT_PAPER: 5, INPUT_BODY: 2}

# ---- packed per-robot arrays of the control step ------------------------------------------
N_IN = 10      # pose (3), reference (6), dt
N_FORM = 6     # rho, theta, rho_dot, theta_dot, rho_ddot, theta_ddot
S_PI1, S_PI2, S_HEADING, S_ALPHA, S_HOLD = 0, 2, 4, 5, 7
N_STATE = 8    # pi_1 (2), pi_2 (2), unwrapped heading, alpha_M_hat (2), adaptation held (0/1)
O_U, O_UCMD, O_Z, O_E, O_ZDOT_HAT, O_V_HAT, O_SIGNAL, O_WNORM, O_VDOT = range(0, 18, 2)
N_OUT = 18     # O_VDOT: the law's intended v_dot (what the safety filter starts from)

# ---- safety filter options (one row per robot) and its per-robot report ---------------------
# SAFE_EMF1/2, SAFE_COR1/2: the follower's model of v_dot = A u + f(v) (core.safety.drift_row)
(SAFE_ENABLED, SAFE_MIN_DISTANCE, SAFE_LOOKAHEAD, SAFE_RATE, SAFE_SHARE, SAFE_WALL, SAFE_X_MIN,
 SAFE_X_MAX, SAFE_Y_MIN, SAFE_Y_MAX, SAFE_ALPHA, SAFE_BETA, SAFE_RANGE, SAFE_SIDESTEP,
 SAFE_EMF1, SAFE_EMF2, SAFE_COR1, SAFE_COR2, SAFE_HOLD_ADAPTATION) = range(19)
N_SAFETY = 19
(I_STATUS, I_MARGIN, I_WALL_MARGIN, I_DU, I_ACTIVE) = range(5)
N_INFO = 5
SAFETY_INACTIVE, SAFETY_FILTERED, SAFETY_NO_VOLTAGE_ROWS, SAFETY_BRAKING = range(4)

# ---- plant coefficient table: one row per robot --------------------------------------------
# [m, I, K_1, 2 K_2 / r^2, m_c d, b, r, viscous, coulomb, amplitude, frequency,
#  map00, map01, map10, map11]
N_PLANT = 15

# ---- metric accumulators of a batch run: one row per robot ---------------------------------
(A_SUM_E1, A_SUM_E2, A_SUM_U1, A_SUM_U2, A_MAX_U, A_MAX_UCMD, A_MAX_UCMD_LATE, A_LAST_ABOVE,
 A_SUM_E_WIN, A_MAX_E_WIN, A_SUM_E_LAST, A_MAX_W1, A_MAX_W2, A_SATURATED, A_SUM_VEL_ERR,
 A_DIVERGED, A_STEPS, A_N_WIN, A_N_LAST, A_MAX_E_LAST) = range(20)
# teams that hear each other (run_team): true distance to the nearest team-mate (m, min),
# steps the filter changed the command / braked, smallest filter margin (m)
A_MIN_DIST, A_SAFE_FILTERED, A_SAFE_BRAKING, A_MIN_MARGIN = range(20, 24)
# recovery after the start and after every formation change: step since which the robot
# waits to be back within RECOVERY_ERROR (-1: not waiting), longest wait (steps; -1 none)
A_RECOVER_FROM, A_MAX_RECOVERY = 24, 25
N_ACC = 26
RECOVERY_ERROR = 0.02      # m: "back in formation" (issue #22: under 2 cm)
F_SETTLED = 6              # batch formation rows: column 6 = 1 when no change is under way
N_FORM_BATCH = 7
DIVERGENCE_ERROR = 1.0e3   # m: a robot this far from its place has diverged; it is stopped
SETTLING_THRESHOLD = 0.1   # m (metrics.SETTLING_THRESHOLD)

# ---- recorded series of a batch run (steps, robots, 2) -------------------------------------
(R_U, R_UCMD, R_E_MEAS, R_ZDOT_HAT, R_V_HAT, R_W_NORM, R_ALPHA, R_SIGNAL, R_V) = range(9)
N_SERIES2 = 9
# run_team's recorded filter series (steps, robots): status, margins, nearest team-mate
RS_STATUS, RS_MARGIN, RS_WALL, RS_DISTANCE = range(4)
N_SERIES_SAFE = 4


_KERNELS = []   # (module global, Python function, parallel): what :func:`jit` compiles


def _njit(parallel=False, name=None):
    """Register ``fn`` for :func:`jit` under ``name`` (default its own); return it as is."""
    def wrap(fn):
        _KERNELS.append((name or fn.__name__, fn, parallel))
        return fn
    return wrap


_prange = range   # numba.prange once :func:`jit` ran


@_njit()
def wrap_angle(a):
    """Wrap to [-pi, pi) (:func:`.geometry.wrap_angle`)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@_njit()
def observer_coefficients(delta, gamma_1, dt, out):
    """
    Zero-order-hold discretization of (21)-(22) for one robot (``observer.zoh_matrices``).

    ``out = (Phi00, Phi01, Gamma0, Phi10, Phi11, Gamma1)`` with
    ``pi_k = Phi pi_{k-1} + Gamma z_k``; real arithmetic in the three cases of the
    discriminant of ``s^2 + (gamma_1/delta) s + 1/delta^2``.
    """
    a01 = 1.0 / delta
    a10 = -1.0 / delta
    a11 = -gamma_1 / delta
    h = -0.5 * gamma_1 / delta
    disc = h * h - 1.0 / (delta * delta)
    scale = math.exp(h * dt)
    if disc > 0.0:
        q = math.sqrt(disc)
        if abs(q * dt) < 1e-8:
            sinhc, cosh = dt, 1.0
        else:
            sinhc, cosh = math.sinh(q * dt) / q, math.cosh(q * dt)
    elif disc < 0.0:
        q = math.sqrt(-disc)
        if abs(q * dt) < 1e-8:
            sinhc, cosh = dt, 1.0
        else:
            sinhc, cosh = math.sin(q * dt) / q, math.cos(q * dt)
    else:
        sinhc, cosh = dt, 1.0
    c0 = scale * (cosh - h * sinhc)
    c1 = scale * sinhc
    p00 = c0
    p01 = c1 * a01
    p10 = c1 * a10
    p11 = c0 + c1 * a11
    # Gamma = A^{-1} (Phi - I) B, B = (0, 1/delta)
    mb0 = p01 / delta
    mb1 = (p11 - 1.0) / delta
    out[0] = p00
    out[1] = p01
    out[2] = -gamma_1 * delta * mb0 - delta * mb1
    out[3] = p10
    out[4] = p11
    out[5] = delta * mb0


@_njit()
def control_robot(i, inp, gains, form, centers, inv_width, mode, state, flags, w, xi, coef,
                  out):
    """
    One control period of robot ``i``: observer, network, law (33) or (60), laws (31)-(32).

    Row ``i`` of: ``inp`` (N, ``N_IN``) = measured pose, leader reference
    ``(x_d, y_d, x_d_dot, y_d_dot, x_d_ddot, y_d_ddot)`` and ``dt`` (s since the
    robot's previous step, 0 on the first); ``form`` (N, ``N_FORM``) = ``rho``,
    ``theta`` and the formation-vector rates ``(rho_dot, theta_dot, rho_ddot,
    theta_ddot)``; ``state`` (N, ``N_STATE``) = observer ``pi_1``, ``pi_2``, unwrapped
    heading, ``alpha_M_hat``, adaptation held (set by :func:`safety_robot`); ``flags``
    (N, 2) = observer initialized, heading known;
    ``w`` (N, 2, l) weights; ``out`` (N, ``N_OUT``) = ``u``, ``u_commanded``, ``z``,
    ``e``, ``z_dot_hat``, ``v_hat``, error signal, weight norms (pairs).  A robot whose
    pose or reference is not finite gets zero voltages (other outputs NaN) and keeps
    its state untouched.  ``xi`` (l,) and ``coef`` (6,) are scratch.  Returns True
    when the input was valid.
    """
    g = gains[i]
    x, y, yaw = inp[i, 0], inp[i, 1], inp[i, 2]
    ok = True
    for k in range(9):
        ok = ok and math.isfinite(inp[i, k])
    if not ok:
        out[i, O_U] = 0.0
        out[i, O_U + 1] = 0.0
        for k in range(O_UCMD, O_WNORM):
            out[i, k] = np.nan
        out[i, O_VDOT] = np.nan
        out[i, O_VDOT + 1] = np.nan
        for k in range(2):
            s = 0.0
            for j in range(w.shape[2]):
                s += w[i, k, j] * w[i, k, j]
            out[i, O_WNORM + k] = math.sqrt(s)
        return False
    # continuous heading (the measured yaw is wrapped)
    if flags[i, 1]:
        phi = state[i, S_HEADING] + wrap_angle(yaw - state[i, S_HEADING])
    else:
        phi = yaw
        flags[i, 1] = True
    state[i, S_HEADING] = phi
    r_, th = form[i, 0], form[i, 1]
    psi = phi + th
    c_phi, s_phi = math.cos(phi), math.sin(phi)
    c_psi, s_psi = math.cos(psi), math.sin(psi)
    rc, rs = r_ * c_psi, r_ * s_psi
    z0, z1 = x + rc, y + rs                                       # (9)
    # high-gain observer (21)-(23)
    delta = g[G_DELTA]
    step = inp[i, 9]
    if not flags[i, 0]:
        state[i, S_PI2] = 0.0
        state[i, S_PI2 + 1] = 0.0
        if g[G_OBS_ZERO_INIT] != 0.0:
            state[i, S_PI1] = 0.0
            state[i, S_PI1 + 1] = 0.0
        else:
            state[i, S_PI1] = z0
            state[i, S_PI1 + 1] = z1
        flags[i, 0] = True
    elif step > 0.0:
        if g[G_OBS_EULER] != 0.0:
            kk = step / delta
            for d in range(2):
                zz = z0 if d == 0 else z1
                a, b = state[i, S_PI1 + d], state[i, S_PI2 + d]
                state[i, S_PI1 + d] = a + kk * b
                state[i, S_PI2 + d] = b + kk * (-g[G_GAMMA1] * b - a + zz)
        else:
            observer_coefficients(delta, g[G_GAMMA1], step, coef)
            for d in range(2):
                zz = z0 if d == 0 else z1
                a, b = state[i, S_PI1 + d], state[i, S_PI2 + d]
                state[i, S_PI1 + d] = coef[0] * a + coef[1] * b + coef[2] * zz
                state[i, S_PI2 + d] = coef[3] * a + coef[4] * b + coef[5] * zz
    zd0, zd1 = state[i, S_PI2] / delta, state[i, S_PI2 + 1] / delta   # (23)
    lim = g[G_OBS_VLIM]
    if lim > 0.0:
        zd0 = min(max(zd0, -lim), lim)
        zd1 = min(max(zd1, -lim), lim)
    # J^{-1} (10), det J = rho cos theta
    det = c_phi * rc + rs * s_phi
    j00, j01, j10, j11 = rc / det, rs / det, -s_phi / det, c_phi / det
    q0, q1, q2, q3 = form[i, 2], form[i, 3], form[i, 4], form[i, 5]
    moving = q0 != 0.0 or q1 != 0.0 or q2 != 0.0 or q3 != 0.0
    ra, rb = zd0, zd1
    if moving:  # subtract R q_dot, R = dh/dq
        ra = zd0 - (c_psi * q0 - r_ * s_psi * q1)
        rb = zd1 - (s_psi * q0 + r_ * c_psi * q1)
    v1 = j00 * ra + j01 * rb                                      # (24)
    v2 = j10 * ra + j11 * rb
    # RBF network (16)-(17)
    n_nodes = centers.shape[0]
    nn0 = 0.0
    nn1 = 0.0
    for j in range(n_nodes):
        if mode == INPUT_PAPER:
            d0 = x - centers[j, 0]
            d1 = y - centers[j, 1]
            d2 = phi - centers[j, 2]
            d3 = v1 - centers[j, 3]
            d4 = v2 - centers[j, 4]
            s = (d0 * d0 * inv_width[i, j, 0] + d1 * d1 * inv_width[i, j, 1]
                 + d2 * d2 * inv_width[i, j, 2] + d3 * d3 * inv_width[i, j, 3]
                 + d4 * d4 * inv_width[i, j, 4])
        else:
            d0 = v1 - centers[j, 0]
            d1 = v2 - centers[j, 1]
            s = d0 * d0 * inv_width[i, j, 0] + d1 * d1 * inv_width[i, j, 1]
        xi[j] = math.exp(-s)
        nn0 += w[i, 0, j] * xi[j]
        nn1 += w[i, 1, j] * xi[j]
    law = g[G_LAW]
    rotate = mode == INPUT_BODY and law == LAW_PROPOSED
    if rotate:  # body-frame network output, rotated into the world frame of z
        nn0, nn1 = c_phi * nn0 - s_phi * nn1, s_phi * nn0 + c_phi * nn1
    e0, e1 = z0 - inp[i, 3], z1 - inp[i, 4]
    if law == LAW_PROPOSED:
        ed0, ed1 = zd0 - inp[i, 5], zd1 - inp[i, 6]               # (33)
        t0, t1 = math.tanh(e0), math.tanh(e1)
        s0 = ed0 + g[G_LP1] * t0                                  # (29)
        s1 = ed1 + g[G_LP2] * t1
        h0, h1 = math.tanh(s0 / g[G_EPS1]), math.tanh(s1 / g[G_EPS2])
        eta0 = (inp[i, 7] - g[G_KP1] * s0 - g[G_LP1] * (1.0 - t0 * t0) * ed0 - nn0
                - h0 * state[i, S_ALPHA])                         # (30)
        eta1 = (inp[i, 8] - g[G_KP2] * s1 - g[G_LP2] * (1.0 - t1 * t1) * ed1 - nn1
                - h1 * state[i, S_ALPHA + 1])
        if moving:  # drift of (12) with the formation-change terms (formation.drift)
            dpsi = v2 + q1
            a0 = -s_phi * v2 * v1 + (-q0 * s_psi - r_ * c_psi * dpsi) * v2
            a1 = c_phi * v2 * v1 + (q0 * c_psi - r_ * s_psi * dpsi) * v2
            a0 = (a0 + q2 * c_psi - q0 * s_psi * dpsi - q3 * r_ * s_psi
                  - q1 * (q0 * s_psi + r_ * c_psi * dpsi))
            a1 = (a1 + q2 * s_psi + q0 * c_psi * dpsi + q3 * r_ * c_psi
                  + q1 * (q0 * c_psi - r_ * s_psi * dpsi))
        else:  # L_f^2 h
            a0 = v2 * (-s_phi * v1 - rc * v2)
            a1 = v2 * (c_phi * v1 - rs * v2)
        m00 = g[G_IG00] * j00 + g[G_IG01] * j10                   # D_hat^{-1} (13)
        m01 = g[G_IG00] * j01 + g[G_IG01] * j11
        m10 = g[G_IG10] * j00 + g[G_IG11] * j10
        m11 = g[G_IG10] * j01 + g[G_IG11] * j11
        c0 = m00 * (eta0 - a0) + m01 * (eta1 - a1)
        c1 = m10 * (eta0 - a0) + m11 * (eta1 - a1)
        vd0 = j00 * (eta0 - a0) + j01 * (eta1 - a1)               # intended v_dot = J^{-1}(..)
        vd1 = j10 * (eta0 - a0) + j11 * (eta1 - a1)
    else:
        jz0 = j00 * e0 + j01 * e1                                 # (61)
        jz1 = j10 * e0 + j11 * e1
        s0 = v1 + g[G_K1] * jz0
        s1 = v2 + g[G_K1] * jz1
        h0, h1 = math.tanh(s0 / g[G_EPS1]), math.tanh(s1 / g[G_EPS2])
        sign = g[G_NN_SIGN]
        nu0 = -jz0 - g[G_K2] * s0 + sign * nn0 - h0 * state[i, S_ALPHA]  # (60)
        nu1 = -jz1 - g[G_K2] * s1 + sign * nn1 - h1 * state[i, S_ALPHA + 1]
        if g[G_GENERALIZED] != 0.0:
            c0 = nu0 + nu1 / g[G_B]
            c1 = nu0 - nu1 / g[G_B]
        else:
            c0, c1 = nu0, nu1
        # intended v_dot = A u, A = IG^{-1} = K_1 M_bar^{-1} B_bar (nominal)
        ig_det = g[G_IG00] * g[G_IG11] - g[G_IG01] * g[G_IG10]
        vd0 = (g[G_IG11] * c0 - g[G_IG01] * c1) / ig_det
        vd1 = (-g[G_IG10] * c0 + g[G_IG00] * c1) / ig_det
    # adaptive laws (31)-(32), forward Euler over the real step; held (S_HOLD) in a period
    # after one whose command the safety filter changed: the law must not integrate the
    # error the filter makes (anti-windup, docs/paper_notes.md "Safety filter")
    if step > 0.0 and state[i, S_HOLD] == 0.0:
        if rotate:
            a_s0 = c_phi * s0 + s_phi * s1
            a_s1 = -s_phi * s0 + c_phi * s1
        else:
            a_s0, a_s1 = s0, s1
        k0 = step * g[G_GW1]
        k1 = step * g[G_GW2]
        for j in range(n_nodes):
            w[i, 0, j] += k0 * (xi[j] * a_s0 - g[G_SW1] * w[i, 0, j])
            w[i, 1, j] += k1 * (xi[j] * a_s1 - g[G_SW2] * w[i, 1, j])
        ga = step * g[G_GA]
        a0_, a1_ = state[i, S_ALPHA], state[i, S_ALPHA + 1]
        state[i, S_ALPHA] = a0_ + ga * (h0 * s0 - g[G_OM1] * (a0_ - g[G_AM01]))
        state[i, S_ALPHA + 1] = a1_ + ga * (h1 * s1 - g[G_OM2] * (a1_ - g[G_AM02]))
    vlim = g[G_VLIM]
    out[i, O_UCMD], out[i, O_UCMD + 1] = c0, c1
    if math.isfinite(c0) and math.isfinite(c1):
        out[i, O_U] = min(max(c0, -vlim), vlim)
        out[i, O_U + 1] = min(max(c1, -vlim), vlim)
    else:  # a non-finite command never reaches a motor
        out[i, O_U] = 0.0
        out[i, O_U + 1] = 0.0
    out[i, O_Z], out[i, O_Z + 1] = z0, z1
    out[i, O_E], out[i, O_E + 1] = e0, e1
    out[i, O_ZDOT_HAT], out[i, O_ZDOT_HAT + 1] = zd0, zd1
    out[i, O_V_HAT], out[i, O_V_HAT + 1] = v1, v2
    out[i, O_SIGNAL], out[i, O_SIGNAL + 1] = s0, s1
    out[i, O_VDOT], out[i, O_VDOT + 1] = vd0, vd1
    for k in range(2):
        s = 0.0
        for j in range(n_nodes):
            s += w[i, k, j] * w[i, k, j]
        out[i, O_WNORM + k] = math.sqrt(s)
    return True


# ---- safety filter between robots (docs/paper_notes.md, "Safety filter") ---------------------

@_njit()
def protected_point(x, y, yaw, lookahead):
    """Return the look-ahead point ``c = p + l (cos phi, sin phi)`` the filter keeps apart."""
    return x + lookahead * math.cos(yaw), y + lookahead * math.sin(yaw)


@_njit()
def track_neighbour(trk, j, m0, m1, dt, alpha, beta):
    """
    Alpha-beta tracker of neighbour ``j``'s protected point: ``trk[j]`` = (c (2), c_dot (2)).

    ``(m0, m1)`` is the point measured ``dt`` s after the previous update.  A row
    that is NaN (never heard) or a non-positive ``dt`` restarts the track at the
    measurement with zero velocity.
    """
    if not (math.isfinite(trk[j, 0]) and math.isfinite(trk[j, 2]) and dt > 0.0):
        trk[j, 0], trk[j, 1], trk[j, 2], trk[j, 3] = m0, m1, 0.0, 0.0
        return
    p0 = trk[j, 0] + trk[j, 2] * dt
    p1 = trk[j, 1] + trk[j, 3] * dt
    r0, r1 = m0 - p0, m1 - p1
    trk[j, 0] = p0 + alpha * r0
    trk[j, 1] = p1 + alpha * r1
    trk[j, 2] += beta / dt * r0
    trk[j, 3] += beta / dt * r1


@_njit()
def solve_qp2(G, hv, m, da):
    """
    Exact ``min |da|^2  s.t.  G[r] . da >= hv[r]`` for the ``m`` rows of a 2-D problem.

    The optimum of a 2-D QP has at most two active rows, so it is the feasible
    point of least norm among ``0``, the projections onto each row's boundary and
    the intersections of each pair ``k < q`` of boundaries.  Writes it into ``da`` and
    returns True; returns False (``da`` untouched) when no candidate is feasible.
    """
    best = math.inf
    b0 = 0.0
    b1 = 0.0
    for cand in range(-1, m + m * m):
        if cand < 0:            # the unconstrained optimum
            x0, x1 = 0.0, 0.0
        elif cand < m:          # row cand active
            g0, g1 = G[cand, 0], G[cand, 1]
            n2 = g0 * g0 + g1 * g1
            if n2 <= 0.0:
                continue
            x0, x1 = hv[cand] * g0 / n2, hv[cand] * g1 / n2
        else:                   # rows k < l active
            k, q = (cand - m) // m, (cand - m) % m
            if q <= k:
                continue
            det = G[k, 0] * G[q, 1] - G[k, 1] * G[q, 0]
            scale = math.hypot(G[k, 0], G[k, 1]) * math.hypot(G[q, 0], G[q, 1])
            if abs(det) <= 1e-12 * scale or scale == 0.0:
                continue
            x0 = (hv[k] * G[q, 1] - hv[q] * G[k, 1]) / det
            x1 = (G[k, 0] * hv[q] - G[q, 0] * hv[k]) / det
        n = x0 * x0 + x1 * x1
        if n >= best:
            continue
        ok = True
        for r in range(m):
            slack = G[r, 0] * x0 + G[r, 1] * x1 - hv[r]
            if slack < -1e-9 * (1.0 + abs(hv[r])):
                ok = False
                break
        if ok:
            best, b0, b1 = n, x0, x1
    if best == math.inf:
        return False
    da[0], da[1] = b0, b1
    return True


@_njit()
def safety_robot(i, inp, out, gains, safety, nb, n_nb, info, state):
    """
    Filter robot ``i``'s voltages so that it keeps apart from its neighbours and the walls.

    Exponential control barrier functions of relative degree two on the protected
    point ``c_i`` (:func:`protected_point`), ``h_dd + 2 lam h_d + lam^2 h >= 0`` with
    ``h = |c_i - c_j| - (D + 2 l)`` per neighbour ``nb[i, j] = (c_j, c_dot_j)``
    (``j < n_nb[i]``, tracked by :func:`track_neighbour`; farther than the range, or
    not finite: ignored) and ``h`` = the distance to each finite wall minus its
    margin.  ``c_ddot = L v_dot + d_c`` with the follower's model
    ``v_dot = A u + f(v)`` (``A = IG^{-1}``; ``f``: back-EMF and the ``m_c d``
    terms of (6), columns ``SAFE_EMF*``/``SAFE_COR*``) is affine in the voltages, so
    each row is linear in the voltage change ``du``; the QP ``min |du - b|^2`` over
    the barrier rows and the voltage limit (``|u + du| <= u_limit``) is solved
    exactly by :func:`solve_qp2`.  ``b`` is the right-hand tie-break: for every
    violated neighbour row, the voltage change that turns that much of the blocked
    acceleration into one to the right of the approach (``SAFE_SIDESTEP`` times it;
    0 = none); it only moves the objective, never a constraint.  ``inp`` and
    ``out`` are :func:`control_robot`'s rows (the measured pose, ``u`` clamped,
    ``v_hat``); the filtered voltages overwrite ``out[i, O_U:O_U + 2]``.  When the
    command satisfies every barrier row it is left bit for bit.  Infeasible: the
    voltage rows are dropped (the clamp applies after); still infeasible: brake
    (``c_ddot = -2 lam c_dot``), then clamp.  ``state[i, S_HOLD]`` is set when the
    command was changed and ``SAFE_HOLD_ADAPTATION`` is on (the next period's
    adaptive laws pause, :func:`control_robot`).  ``info[i]`` = status
    (``SAFETY_*``), smallest ``|c_i - c_j| - (D + 2 l)``, smallest wall margin (both
    ``inf`` when none), ``|du|`` (V) and the number of active rows.
    """
    s = safety[i]
    info[i, I_STATUS] = SAFETY_INACTIVE
    info[i, I_MARGIN] = math.inf
    info[i, I_WALL_MARGIN] = math.inf
    info[i, I_DU] = 0.0
    info[i, I_ACTIVE] = 0.0
    state[i, S_HOLD] = 0.0
    if s[SAFE_ENABLED] == 0.0:
        return
    g = gains[i]
    ell, lam, share = s[SAFE_LOOKAHEAD], s[SAFE_RATE], s[SAFE_SHARE]
    x, y, yaw = inp[i, 0], inp[i, 1], inp[i, 2]
    u0, u1 = out[i, O_U], out[i, O_U + 1]
    w0, w1 = out[i, O_V_HAT], out[i, O_V_HAT + 1]
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw)
            and math.isfinite(w0) and math.isfinite(w1)):
        return     # no valid step: the kernel already commanded zero
    cph, sph = math.cos(yaw), math.sin(yaw)
    ig00, ig01, ig10, ig11 = g[G_IG00], g[G_IG01], g[G_IG10], g[G_IG11]
    det = ig00 * ig11 - ig01 * ig10
    a00, a01, a10, a11 = ig11 / det, -ig01 / det, -ig10 / det, ig00 / det    # A = IG^{-1}
    # the model's v_dot under the clamped command: A u + f(v), f = back-EMF and (6)'s m_c d
    vd0 = a00 * u0 + a01 * u1 - s[SAFE_EMF1] * w0 - s[SAFE_COR1] * w1 * w1
    vd1 = a10 * u0 + a11 * u1 - s[SAFE_EMF2] * w1 + s[SAFE_COR2] * w0 * w1
    c0, c1 = x + ell * cph, y + ell * sph
    cd0 = cph * w0 - ell * sph * w1                     # c_dot = L v
    cd1 = sph * w0 + ell * cph * w1
    a0 = cph * vd0 - ell * sph * vd1 + w1 * (-sph * w0 - ell * cph * w1)   # L v_dot + d_c
    a1 = sph * vd0 + ell * cph * vd1 + w1 * (cph * w0 - ell * sph * w1)
    # d c_ddot / du = N = L A
    n00 = cph * a00 - ell * sph * a10
    n01 = cph * a01 - ell * sph * a11
    n10 = sph * a00 + ell * cph * a10
    n11 = sph * a01 + ell * cph * a11
    ndet = n00 * n11 - n01 * n10
    m = n_nb[i]
    G = np.empty((m + 8, 2))
    hv = np.empty(m + 8)
    rows = 0
    violated = False
    side0, side1 = 0.0, 0.0    # tie-break: wanted sideways change of c_ddot
    ds = s[SAFE_MIN_DISTANCE] + 2.0 * ell
    for j in range(m + 4):
        if j < m:     # neighbour j: unit normal k = (c_i - c_j) / |.|
            q0, q1, qd0, qd1 = nb[i, j, 0], nb[i, j, 1], nb[i, j, 2], nb[i, j, 3]
            if not (math.isfinite(q0) and math.isfinite(q1) and math.isfinite(qd0)
                    and math.isfinite(qd1)):
                continue
            dist = math.hypot(c0 - q0, c1 - q1)
            if dist > s[SAFE_RANGE] or dist <= 0.0:
                continue
            k0, k1 = (c0 - q0) / dist, (c1 - q1) / dist
            dv0, dv1 = cd0 - qd0, cd1 - qd1
            h = dist - ds
            info[i, I_MARGIN] = min(info[i, I_MARGIN], h)
            hd = k0 * dv0 + k1 * dv1
            curvature = (dv0 * dv0 + dv1 * dv1 - hd * hd) / dist
            part = share
        else:         # wall: inward normal k, h = k . c - (bound + margin)
            wall = j - m
            bound = s[SAFE_X_MIN + wall]
            if not math.isfinite(bound):
                continue
            k0 = 1.0 if wall == 0 else (-1.0 if wall == 1 else 0.0)
            k1 = 1.0 if wall == 2 else (-1.0 if wall == 3 else 0.0)
            offset = s[SAFE_WALL] + ell
            h = k0 * c0 + k1 * c1 - (bound + offset if wall % 2 == 0 else -bound + offset)
            info[i, I_WALL_MARGIN] = min(info[i, I_WALL_MARGIN], h)
            hd = k0 * cd0 + k1 * cd1
            curvature = 0.0
            part = 1.0
        # k . (a0 + N du) >= -part (curvature + 2 lam h_d + lam^2 h): this robot's part of
        # h_dd + 2 lam h_d + lam^2 h >= 0 (h_dd = curvature + k . (c_ddot_i - c_ddot_j))
        G[rows, 0] = k0 * n00 + k1 * n10
        G[rows, 1] = k0 * n01 + k1 * n11
        hv[rows] = -part * (curvature + 2.0 * lam * hd + lam * lam * h) - (k0 * a0 + k1 * a1)
        if hv[rows] > 0.0:
            violated = True
            if j < m:   # right of the approach direction d = -k: (d1, -d0) = (-k1, k0)
                side0 -= hv[rows] * k1
                side1 += hv[rows] * k0
        rows += 1
    if not violated:
        return
    barrier_rows = rows
    lim = g[G_VLIM]
    for k in range(2):
        uk = u0 if k == 0 else u1
        G[rows, 0], G[rows, 1] = (-1.0, 0.0) if k == 0 else (0.0, -1.0)   # u_k + du_k <= lim
        hv[rows] = uk - lim
        G[rows + 1, 0], G[rows + 1, 1] = (1.0, 0.0) if k == 0 else (0.0, 1.0)
        hv[rows + 1] = -lim - uk
        rows += 2
    # objective min |du - b|^2: solve for x = du - b with the rows shifted by G b
    gain = s[SAFE_SIDESTEP]
    b0 = gain * (n11 * side0 - n01 * side1) / ndet
    b1 = gain * (-n10 * side0 + n00 * side1) / ndet
    shifted = np.empty(rows)
    du = np.zeros(2)
    status = SAFETY_FILTERED
    solved = False
    for attempt in range(4):   # (bias, voltage rows): (y, y), (n, y), (y, n), (n, n)
        use_bias = attempt % 2 == 0
        if use_bias and gain == 0.0:
            continue
        n_rows = rows if attempt < 2 else barrier_rows
        bb0, bb1 = (b0, b1) if use_bias else (0.0, 0.0)
        for r in range(n_rows):
            shifted[r] = hv[r] - (G[r, 0] * bb0 + G[r, 1] * bb1)
        if solve_qp2(G, shifted, n_rows, du):
            du[0] += bb0
            du[1] += bb1
            status = SAFETY_FILTERED if attempt < 2 else SAFETY_NO_VOLTAGE_ROWS
            rows = n_rows
            solved = True
            break
    if not solved:
        status = SAFETY_BRAKING          # c_ddot = -2 lam c_dot: du = N^{-1} da
        rows = barrier_rows
        da0 = -2.0 * lam * cd0 - a0
        da1 = -2.0 * lam * cd1 - a1
        du[0] = (n11 * da0 - n01 * da1) / ndet
        du[1] = (-n10 * da0 + n00 * da1) / ndet
    active = 0
    for r in range(rows):
        if abs(G[r, 0] * du[0] + G[r, 1] * du[1] - hv[r]) <= 1e-6 * (1.0 + abs(hv[r])):
            active += 1
    f0, f1 = u0 + du[0], u1 + du[1]
    if math.isfinite(f0) and math.isfinite(f1):
        out[i, O_U] = min(max(f0, -lim), lim)
        out[i, O_U + 1] = min(max(f1, -lim), lim)
    else:
        out[i, O_U] = 0.0
        out[i, O_U + 1] = 0.0
    info[i, I_STATUS] = status
    info[i, I_DU] = math.hypot(out[i, O_U] - u0, out[i, O_U + 1] - u1)
    info[i, I_ACTIVE] = active
    if s[SAFE_HOLD_ADAPTATION] != 0.0:
        state[i, S_HOLD] = 1.0


def _safety_step(inp, out, gains, safety, nb, n_nb, info, state):
    """Run :func:`safety_robot` for every robot (the node's step after ``control_step``)."""
    for i in range(inp.shape[0]):
        safety_robot(i, inp, out, gains, safety, nb, n_nb, info, state)


safety_step = _njit(name='safety_step')(_safety_step)


def _control_step(inp, gains, form, centers, inv_width, mode, state, flags, w, out, valid):
    """Run :func:`control_robot` for every robot (the node's and the team's step)."""
    xi = np.empty(max(centers.shape[0], 1))
    coef = np.empty(6)
    for i in range(inp.shape[0]):
        valid[i] = control_robot(i, inp, gains, form, centers, inv_width, mode, state, flags, w,
                                 xi, coef, out)


control_step = _njit(name='control_step')(_control_step)


@_njit()
def plant_derivative(k, c_phi, s_phi, v0, v1, td):
    """
    Rates of (6)-(7) with friction (57) and disturbance ``td`` (58), one robot.

    ``k`` = :func:`plant_constants` of the robot and its held voltages; ``c_phi``,
    ``s_phi`` the heading's cosine and sine.  Returns ``(x_dot, y_dot, v1_dot, v2_dot)``
    (``phi_dot = v2``).
    """
    f0 = k[0] * v0 + k[1] * np.sign(v0)
    f1 = k[0] * v1 + k[1] * np.sign(v1)
    g0 = k[2] * (f0 + td) + k[3] * (f1 + td)
    g1 = k[4] * (f0 + td) + k[5] * (f1 + td)
    w_ = k[6] * v1
    return (v0 * c_phi, v0 * s_phi,
            (k[7] - (k[8] * v0 + w_ * v1) - g0) * k[9],
            (k[10] - (-w_ * v0 + k[11] * v1) - g1) * k[12])


@_njit()
def plant_constants(c, u0, u1):
    """Per-hold constants of (6)-(7): friction, force map, drive ``K_1 B_bar u``, 1/m, 1/I."""
    return (c[7], c[8], c[11], c[12], c[13], c[14], c[4],
            c[2] * (u0 + u1) / c[6], c[3], 1.0 / c[0],
            c[2] * c[5] * (u0 - u1) / c[6], c[5] * c[5] * c[3], 1.0 / c[1])


@_njit()
def rotate(c, s, delta):
    """``(cos(a + delta), sin(a + delta))`` from ``cos a``, ``sin a``; series for small delta."""
    if abs(delta) < 1e-3:
        d2 = delta * delta
        cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 / 720.0))
        sd = delta * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 / 5040.0)))
    else:
        cd, sd = math.cos(delta), math.sin(delta)
    return c * cd - s * sd, s * cd + c * sd


@_njit()
def plant_robot(i, c, p, v, u0, u1, t0, nsteps, dt, rk4):
    """
    Integrate robot ``i`` over ``nsteps`` substeps of ``dt`` under held voltages.

    The heading's cosine and sine at the RK stages and the disturbance's phase are
    advanced by rotation (exact trigonometry once per call, series for the small
    angles of a substep, error below 1e-15 per call).
    """
    ci = c[i]
    k = plant_constants(ci, u0, u1)
    amp, freq = ci[9], ci[10]
    x0, x1, x2, x3, x4 = p[i, 0], p[i, 1], p[i, 2], v[i, 0], v[i, 1]
    h = 0.5 * dt
    e_ = dt / 6.0
    cp, sp = math.cos(x2), math.sin(x2)
    # disturbance phase: (cos, sin) of freq t, advanced by freq h per half step
    ct, st = math.cos(freq * t0), math.sin(freq * t0)
    ch, sh = math.cos(freq * h), math.sin(freq * h)
    for _ in range(nsteps):
        td0 = amp * st
        a0, a1, a3, a4 = plant_derivative(k, cp, sp, x3, x4, td0)
        a2 = x4
        if not rk4:
            x0 += dt * a0
            x1 += dt * a1
            x2 += dt * a2
            x3 += dt * a3
            x4 += dt * a4
            cp, sp = rotate(cp, sp, dt * a2)
            ct, st = ct * ch - st * sh, st * ch + ct * sh
            ct, st = ct * ch - st * sh, st * ch + ct * sh
            continue
        ct, st = ct * ch - st * sh, st * ch + ct * sh
        tdh = amp * st
        cb, sb = rotate(cp, sp, h * a2)
        b0, b1, b3, b4 = plant_derivative(k, cb, sb, x3 + h * a3, x4 + h * a4, tdh)
        b2 = x4 + h * a4
        cc, sc = rotate(cp, sp, h * b2)
        c0, c1, c3, c4 = plant_derivative(k, cc, sc, x3 + h * b3, x4 + h * b4, tdh)
        c2 = x4 + h * b4
        ct, st = ct * ch - st * sh, st * ch + ct * sh
        cd, sd = rotate(cp, sp, dt * c2)
        d0, d1, d3, d4 = plant_derivative(k, cd, sd, x3 + dt * c3, x4 + dt * c4, amp * st)
        d2 = x4 + dt * c4
        x0 += e_ * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
        x1 += e_ * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        dphi = e_ * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        x2 += dphi
        x3 += e_ * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
        x4 += e_ * (a4 + 2.0 * b4 + 2.0 * c4 + d4)
        cp, sp = rotate(cp, sp, dphi)
    p[i, 0], p[i, 1], p[i, 2], v[i, 0], v[i, 1] = x0, x1, x2, x3, x4


def _plant_advance(c, p, v, u, t0, nsteps, dt, rk4):
    """Integrate every robot in place (the plant simulator's step)."""
    for i in range(p.shape[0]):
        plant_robot(i, c, p, v, u[i, 0], u[i, 1], t0, nsteps, dt, rk4)


plant_advance = _njit(name='plant_advance')(_plant_advance)


@_njit()
def sense_robot(i, k, k0, p, noise, noise_scale, hist, record, rec_pose, rec_meas):
    """
    Measure robot ``i`` at step ``k``: its measured pose into ``hist[i, k % depth]``.

    ``p + noise[k - k0, i] * noise_scale[i]``, the yaw through a quaternion (as a
    PoseStamped carries it); with ``record`` the true and measured poses of step ``k``.
    """
    depth = hist.shape[1]
    slot = k % depth
    hist[i, slot, 0] = p[i, 0] + noise[k - k0, i, 0] * noise_scale[i, 0]
    hist[i, slot, 1] = p[i, 1] + noise[k - k0, i, 1] * noise_scale[i, 1]
    yaw = p[i, 2] + noise[k - k0, i, 2] * noise_scale[i, 2]
    half = 0.5 * yaw
    qz, qw = math.sin(half), math.cos(half)
    hist[i, slot, 2] = math.atan2(2.0 * (qw * qz + 0.0), 1.0 - 2.0 * (0.0 + qz * qz))
    if record:
        rec_pose[k, i, 0], rec_pose[k, i, 1], rec_pose[k, i, 2] = p[i, 0], p[i, 1], p[i, 2]
        for c in range(3):
            rec_meas[k, i, c] = hist[i, slot, c]


@_njit()
def control_seen(i, k, k0, period, world, ref, delay, drop, gains, form, centers, inv_width,
                 mode, state, flags, w, inp, out, u_hold, dt_acc, hist, windows, acc, record,
                 rec2, xi, coef):
    """
    Run the controller of robot ``i`` at step ``k``; True when it ran.

    It sees the measurement, reference and formation row of step ``k - delay[i]``
    (nothing before) unless ``drop[k - k0, i]`` (the wheels keep the last command and
    the next step integrates over the longer interval); ``u_hold[i]`` takes the
    clamped command; the command metrics go into ``acc`` and, with ``record``, the
    controller's series into ``rec2``.
    """
    depth = hist.shape[1]
    kd = k - delay[i]
    if kd >= 0 and not drop[k - k0, i]:
        ds = kd % depth
        for c in range(3):
            inp[i, c] = hist[i, ds, c]
        wd = world[i]
        for c in range(6):
            inp[i, 3 + c] = ref[kd, wd, c]
        inp[i, 9] = dt_acc[i]
        control_robot(i, inp, gains, form[min(kd, form.shape[0] - 1)], centers, inv_width,
                      mode, state, flags, w, xi, coef, out)
        u_hold[i, 0], u_hold[i, 1] = out[i, O_U], out[i, O_U + 1]
        dt_acc[i] = period
        ucmd = max(abs(out[i, O_UCMD]), abs(out[i, O_UCMD + 1]))
        if not math.isfinite(ucmd):
            ucmd = math.inf
        acc[i, A_MAX_UCMD] = max(acc[i, A_MAX_UCMD], ucmd)
        if k >= windows[i, 1]:
            acc[i, A_MAX_UCMD_LATE] = max(acc[i, A_MAX_UCMD_LATE], ucmd)
        if ucmd > gains[i, G_VLIM]:
            acc[i, A_SATURATED] += 1.0
        acc[i, A_MAX_W1] = max(acc[i, A_MAX_W1], out[i, O_WNORM])
        acc[i, A_MAX_W2] = max(acc[i, A_MAX_W2], out[i, O_WNORM + 1])
        if record:
            for c in range(2):
                rec2[R_UCMD, k, i, c] = out[i, O_UCMD + c]
                rec2[R_E_MEAS, k, i, c] = out[i, O_E + c]
                rec2[R_ZDOT_HAT, k, i, c] = out[i, O_ZDOT_HAT + c]
                rec2[R_V_HAT, k, i, c] = out[i, O_V_HAT + c]
                rec2[R_W_NORM, k, i, c] = out[i, O_WNORM + c]
                rec2[R_ALPHA, k, i, c] = state[i, S_ALPHA + c]
                rec2[R_SIGNAL, k, i, c] = out[i, O_SIGNAL + c]
        return True
    if kd >= 0:
        dt_acc[i] += period
    if record:
        for c in range(2):
            rec2[R_UCMD, k, i, c] = np.nan
            rec2[R_E_MEAS, k, i, c] = np.nan
            rec2[R_ZDOT_HAT, k, i, c] = np.nan
            rec2[R_V_HAT, k, i, c] = np.nan
            rec2[R_W_NORM, k, i, c] = np.nan
            rec2[R_ALPHA, k, i, c] = state[i, S_ALPHA + c]
            rec2[R_SIGNAL, k, i, c] = np.nan
    return False


@_njit()
def hold_robot(i, k, seen, t, period, plant_nsteps, plant_dt, rk4, world, ref, form, coeffs,
               p, v, u_hold, out, gains, windows, acc, record, rec2):
    """
    Finish step ``k`` of robot ``i`` after its controller: true errors, the plant's hold.

    The true error (formation row ``k``) and, when the controller ran (``seen``),
    the velocity-estimation error go into ``acc`` (with the recovery: steps from the
    start, and from the end of every formation change (``form[k, i, F_SETTLED]`` =
    0 while one is under way), until ``||e|| < RECOVERY_ERROR``); the plant holds ``u_hold[i]``
    (clamped, non-finite = 0) from ``t`` for one period.  Returns ``t + period``;
    marks the robot diverged (``A_DIVERGED``) when it is far off or not finite.
    """
    wd = world[i]
    fk = min(k, form.shape[0] - 1)
    r_, th = form[fk, i, 0], form[fk, i, 1]
    psi = p[i, 2] + th
    cps, sps = math.cos(psi), math.sin(psi)
    e0 = p[i, 0] + r_ * cps - ref[k, wd, 0]
    e1 = p[i, 1] + r_ * sps - ref[k, wd, 1]
    en2 = e0 * e0 + e1 * e1
    acc[i, A_SUM_E1] += e0 * e0
    acc[i, A_SUM_E2] += e1 * e1
    if form[fk, i, F_SETTLED] == 0.0:        # a formation change under way
        acc[i, A_RECOVER_FROM] = k + 1.0
    elif acc[i, A_RECOVER_FROM] >= 0.0 and en2 < RECOVERY_ERROR * RECOVERY_ERROR:
        acc[i, A_MAX_RECOVERY] = max(acc[i, A_MAX_RECOVERY], k - acc[i, A_RECOVER_FROM])
        acc[i, A_RECOVER_FROM] = -1.0
    if en2 >= SETTLING_THRESHOLD * SETTLING_THRESHOLD:
        acc[i, A_LAST_ABOVE] = k
    if k >= windows[i, 0]:
        acc[i, A_SUM_E_WIN] += en2
        acc[i, A_N_WIN] += 1.0
        acc[i, A_MAX_E_WIN] = max(acc[i, A_MAX_E_WIN], math.sqrt(en2))
    if k >= windows[i, 2]:
        acc[i, A_SUM_E_LAST] += en2
        acc[i, A_N_LAST] += 1.0
        acc[i, A_MAX_E_LAST] = max(acc[i, A_MAX_E_LAST], math.sqrt(en2))
    phi = p[i, 2]
    zt0 = math.cos(phi) * v[i, 0] - r_ * sps * v[i, 1]
    zt1 = math.sin(phi) * v[i, 0] + r_ * cps * v[i, 1]
    if seen:
        ve0, ve1 = out[i, O_ZDOT_HAT] - zt0, out[i, O_ZDOT_HAT + 1] - zt1
        acc[i, A_SUM_VEL_ERR] += ve0 * ve0 + ve1 * ve1
    if record:
        rec2[R_V, k, i, 0], rec2[R_V, k, i, 1] = v[i, 0], v[i, 1]
    # plant: zero-order hold over one period
    lim = gains[i, G_VLIM]
    u0, u1 = u_hold[i, 0], u_hold[i, 1]
    if not math.isfinite(u0):
        u0 = 0.0
    if not math.isfinite(u1):
        u1 = 0.0
    u0 = min(max(u0, -lim), lim)
    u1 = min(max(u1, -lim), lim)
    acc[i, A_SUM_U1] += u0 * u0
    acc[i, A_SUM_U2] += u1 * u1
    acc[i, A_MAX_U] = max(acc[i, A_MAX_U], max(abs(u0), abs(u1)))
    if record:
        rec2[R_U, k, i, 0], rec2[R_U, k, i, 1] = u0, u1
    plant_robot(i, coeffs, p, v, u0, u1, t, plant_nsteps, plant_dt, rk4)
    acc[i, A_STEPS] += 1.0
    if not (math.sqrt(en2) < DIVERGENCE_ERROR and math.isfinite(p[i, 0])
            and math.isfinite(v[i, 0]) and math.isfinite(v[i, 1])):
        acc[i, A_DIVERGED] = 1.0
    return t + period


def _run_batch(k0, k1, period, plant_nsteps, plant_dt, rk4, t_plant, world, ref, noise,
               noise_scale, delay, drop, gains, form, centers, inv_width, mode, coeffs,
               p, v, u_hold, dt_acc, hist, state, flags, w, inp, out, windows, acc, record,
               rec_pose, rec_meas, rec2):
    """
    Run the closed loop of every robot over control steps ``k0 .. k1-1`` (in parallel).

    Per step ``k`` of robot ``i`` (as :mod:`.simulation` documents):
    :func:`sense_robot`, :func:`control_seen`, :func:`hold_robot`: the sensor
    measures ``p + noise[k - k0, i] * noise_scale[i]`` (yaw through a quaternion);
    the controller sees the measurement and reference of step ``k - delay[i]``
    (nothing before), skips the step when ``drop[k - k0, i]`` (the wheels keep the
    last command and the next step integrates over the longer interval); the plant
    holds the voltages for one period.  ``form`` (S, N, ``N_FORM_BATCH``) holds
    the formation row of every step (row ``min(k, S - 1)``: ``S = 1`` for constant
    formations; column ``F_SETTLED`` is 0 while a change is under way).  ``inp``,
    ``out`` (N, ``N_IN``/``N_OUT``) are scratch rows of :func:`control_robot`.
    ``ref`` (steps, worlds, 6) and ``world`` (N,) pick each robot's leader.
    ``windows`` (N, 3) = step indices from which the windowed error, the late
    command peak and the last-window error are accumulated into ``acc`` (N,
    ``N_ACC``).  With ``record`` the series are written for every step:
    ``rec_pose`` (steps, N, 3) true pose, ``rec_meas`` (steps, N, 3) measured,
    ``rec2`` (``N_SERIES2``, steps, N, 2), rows ``R_*``.
    """
    n = p.shape[0]
    n_nodes = max(centers.shape[0], 1)
    for i in _prange(n):
        xi = np.empty(n_nodes)
        coef = np.empty(6)
        t = t_plant[i]
        for k in range(k0, k1):
            if acc[i, A_DIVERGED] != 0.0:
                break
            sense_robot(i, k, k0, p, noise, noise_scale, hist, record, rec_pose, rec_meas)
            seen = control_seen(i, k, k0, period, world, ref, delay, drop, gains, form, centers,
                                inv_width, mode, state, flags, w, inp, out, u_hold, dt_acc,
                                hist, windows, acc, record, rec2, xi, coef)
            t = hold_robot(i, k, seen, t, period, plant_nsteps, plant_dt, rk4, world, ref, form,
                           coeffs, p, v, u_hold, out, gains, windows, acc, record, rec2)
        t_plant[i] = t


def _run_team(k0, k1, period, plant_nsteps, plant_dt, rk4, t_plant, world, ref, noise,
              noise_scale, delay, drop, gains, form, centers, inv_width, mode, coeffs,
              p, v, u_hold, dt_acc, hist, state, flags, w, inp, out, windows, acc, record,
              rec_pose, rec_meas, rec2, offsets, safety, trk, nb, n_nb, info, rec_safe):
    """
    :func:`_run_batch` for teams whose robots hear each other (members in parallel).

    ``offsets`` (M + 1,) = first robot of each member.  Per step ``k`` of a member:
    every robot's :func:`sense_robot`, then every robot's :func:`control_seen`; a
    robot whose controller ran and whose ``safety[i, SAFE_ENABLED]`` is set then
    hears its team-mates' measurements of the step it controls, tracks each one's
    protected point (:func:`track_neighbour`, one state ``trk[i, j]`` per ordered
    pair, ``j`` = the team-mate's place among robot ``i``'s team-mates) and filters
    its voltages (:func:`safety_robot`); then the true distance of every robot to
    its nearest team-mate goes into ``acc[i, A_MIN_DIST]`` and every robot's
    :func:`hold_robot` runs.  A robot without the filter runs exactly as in
    :func:`_run_batch`.  ``nb`` (N, N - 1 at most, 4), ``n_nb`` (N,), ``info`` (N,
    ``N_INFO``) are :func:`safety_robot`'s scratch; with ``record``, ``rec_safe``
    (``N_SERIES_SAFE``, steps, N) holds rows ``RS_*``: filter status (NaN when the
    controller did not run, -1 without the filter), neighbour and wall margins
    (m), the true distance to the nearest team-mate (m).  Robots of a member
    stay on one thread, so the result does not depend on the number of threads.
    """
    n_nodes = max(centers.shape[0], 1)
    depth = hist.shape[1]
    for m in _prange(offsets.shape[0] - 1):
        a, b = offsets[m], offsets[m + 1]
        xi = np.empty(n_nodes)
        coef = np.empty(6)
        seen = np.zeros(b - a, dtype=np.bool_)
        for k in range(k0, k1):
            for i in range(a, b):
                if acc[i, A_DIVERGED] == 0.0:
                    sense_robot(i, k, k0, p, noise, noise_scale, hist, record, rec_pose,
                                rec_meas)
            for i in range(a, b):
                seen[i - a] = False
                if acc[i, A_DIVERGED] == 0.0:
                    seen[i - a] = control_seen(i, k, k0, period, world, ref, delay, drop, gains,
                                               form, centers, inv_width, mode, state, flags, w,
                                               inp, out, u_hold, dt_acc, hist, windows, acc,
                                               record, rec2, xi, coef)
            for i in range(a, b):
                status, margin, wall = np.nan, np.nan, np.nan
                if seen[i - a] and safety[i, SAFE_ENABLED] != 0.0:
                    ds = (k - delay[i]) % depth
                    ell = safety[i, SAFE_LOOKAHEAD]
                    slot = 0
                    for j in range(a, b):
                        if j == i:
                            continue
                        m0, m1 = protected_point(hist[j, ds, 0], hist[j, ds, 1], hist[j, ds, 2],
                                                 ell)
                        track_neighbour(trk[i], slot, m0, m1, inp[i, 9], safety[i, SAFE_ALPHA],
                                        safety[i, SAFE_BETA])
                        for c in range(4):
                            nb[i, slot, c] = trk[i, slot, c]
                        slot += 1
                    n_nb[i] = slot
                    safety_robot(i, inp, out, gains, safety, nb, n_nb, info, state)
                    u_hold[i, 0], u_hold[i, 1] = out[i, O_U], out[i, O_U + 1]
                    status = info[i, I_STATUS]
                    margin, wall = info[i, I_MARGIN], info[i, I_WALL_MARGIN]
                    if status != SAFETY_INACTIVE:
                        acc[i, A_SAFE_FILTERED] += 1.0
                    if status == SAFETY_BRAKING:
                        acc[i, A_SAFE_BRAKING] += 1.0
                    acc[i, A_MIN_MARGIN] = min(acc[i, A_MIN_MARGIN], margin)
                elif safety[i, SAFE_ENABLED] == 0.0:
                    status = -1.0
                if record:
                    rec_safe[RS_STATUS, k, i] = status
                    rec_safe[RS_MARGIN, k, i] = margin
                    rec_safe[RS_WALL, k, i] = wall
            for i in range(a, b):   # true distances before the hold
                nearest = math.inf
                for j in range(a, b):
                    if j != i:
                        nearest = min(nearest, math.hypot(p[i, 0] - p[j, 0], p[i, 1] - p[j, 1]))
                if acc[i, A_DIVERGED] == 0.0:
                    acc[i, A_MIN_DIST] = min(acc[i, A_MIN_DIST], nearest)
                if record:
                    rec_safe[RS_DISTANCE, k, i] = nearest
            for i in range(a, b):
                if acc[i, A_DIVERGED] == 0.0:
                    t_plant[i] = hold_robot(i, k, seen[i - a], t_plant[i], period, plant_nsteps,
                                            plant_dt, rk4, world, ref, form, coeffs, p, v,
                                            u_hold, out, gains, windows, acc, record, rec2)


def _renamed(fn, name):
    """
    Return a copy of ``fn`` under another name.

    numba names its cache files after the function's qualified name and line, and
    its index does not tell a ``parallel=True`` compilation from a serial one of the
    same function: compiling ``_run_batch`` both ways made the parallel dispatcher
    load the serial machine code from the cache (one thread, measured).  The two
    variants therefore compile two functions with distinct names.
    """
    out = types.FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__,
                             fn.__closure__)
    out.__qualname__ = name
    out.__doc__ = fn.__doc__
    out.__module__ = fn.__module__
    return out


run_batch = _njit(parallel=True, name='run_batch')(_renamed(_run_batch, '_run_batch_parallel'))
run_batch_serial = _njit(name='run_batch_serial')(_run_batch)
run_team = _njit(parallel=True, name='run_team')(_renamed(_run_team, '_run_team_parallel'))
run_team_serial = _njit(name='run_team_serial')(_run_team)


@_njit()
def leader_trajectory(c, p0, u0, u1, nsteps, dts, rk4, out):
    """
    Open-loop WMR leader (Scenario 1): pose and derivatives at every control step.

    Robot 0 of ``c`` (its friction and disturbance zero) starts at ``p0`` (1, 3) at
    rest; before step ``k > 0`` it is integrated over ``nsteps[k]`` substeps of
    ``dts[k]`` (the split :func:`.plant.substeps` makes of ``t_k - t_{k-1}``).
    ``out[k]`` = ``(p, p_dot, p_ddot)`` (9 values), as ``OpenLoopWMRLeader.reference``.
    """
    p = p0.copy()
    v = np.zeros((1, 2))
    k_ = plant_constants(c[0], u0, u1)
    for k in range(out.shape[0]):
        if k > 0:
            plant_robot(0, c, p, v, u0, u1, 0.0, nsteps[k], dts[k], rk4)
        phi, v1, v2 = p[0, 2], v[0, 0], v[0, 1]
        cp, sp = math.cos(phi), math.sin(phi)
        a0, a1, v1d, v2d = plant_derivative(k_, cp, sp, v1, v2, 0.0)
        out[k, 0], out[k, 1], out[k, 2] = p[0, 0], p[0, 1], phi
        out[k, 3], out[k, 4], out[k, 5] = a0, a1, v2
        out[k, 6] = v1d * cp - v1 * v2 * sp
        out[k, 7] = v1d * sp + v1 * v2 * cp
        out[k, 8] = v2d


# ---- back-end selection ----------------------------------------------------------------------

PUBLIC = ('control_step', 'plant_advance', 'run_batch_serial', 'leader_trajectory',
          'safety_step', 'run_team_serial')
"""The entry points the extension exports (:mod:`.aot` gives their signatures)."""


def source_hash():
    """63-bit hash of this file's bytes (compiled into the extension to detect staleness)."""
    with open(__file__, 'rb') as stream:
        digest = hashlib.sha256(stream.read()).digest()
    return int.from_bytes(digest[:8], 'little') >> 1


# x86 instruction-set extensions LLVM may use when it compiles for the host CPU
ISA_FLAGS = ('sse4_1', 'sse4_2', 'popcnt', 'avx', 'avx2', 'fma', 'f16c', 'bmi1', 'bmi2', 'abm',
             'movbe', 'avx512f', 'avx512dq', 'avx512cd', 'avx512bw', 'avx512vl', 'avx512ifma',
             'avx512vbmi', 'avx512_vnni')


def cpu_features():
    """
    Bit mask of :data:`ISA_FLAGS` this CPU has (``/proc/cpuinfo``), -1 if unknown.

    The extension is compiled for the CPU that built it; it is loaded only on a CPU
    with every extension of that one (a copied install on an older CPU would die of
    an illegal instruction, with the motors possibly running).
    """
    try:
        with open('/proc/cpuinfo') as stream:
            line = next((text for text in stream if text.startswith('flags')), '')
    except OSError:
        return -1
    flags = set(line.partition(':')[2].split())
    if not flags:
        return -1
    return sum(1 << i for i, name in enumerate(ISA_FLAGS) if name in flags)


def jit():
    """
    Compile every kernel with numba (from its on-disk cache); return False without numba.

    Idempotent.  Replaces the module's Python functions by numba dispatchers; the
    extension's entry points, when in use, stay bound.
    """
    global numba, _prange, _JITTED
    if _JITTED is not None:
        return _JITTED
    try:
        if os.environ.get('WMR_FORMATION_NO_NUMBA'):
            raise ImportError('disabled by WMR_FORMATION_NO_NUMBA')
        import numba as numba_module
    except ImportError:
        _JITTED = False
        return False
    numba = numba_module
    _prange = numba.prange
    module = globals()
    for name, fn, parallel in _KERNELS:
        module[name] = JIT[name] = numba.njit(cache=True, parallel=parallel, nogil=True)(fn)
    if _AOT is not None:
        for name in PUBLIC:
            module[name] = getattr(_AOT, name)
    _JITTED = True
    return True


def _load_aot():
    if os.environ.get('WMR_FORMATION_NO_NUMBA') or os.environ.get('WMR_FORMATION_NO_AOT'):
        return None
    try:
        from . import _kernel_aot
    except ImportError:
        return None
    if _kernel_aot.source_hash() != source_hash():
        warnings.warn(f'{_kernel_aot.__file__} was built from another version of '
                      f'{__file__} and is ignored; rebuild it with '
                      '`python -m wmr_formation_ros.core.warmup`', RuntimeWarning)
        return None
    built, here = _kernel_aot.cpu_features(), cpu_features()
    if (built != here) if min(built, here) < 0 else (built & ~here):
        warnings.warn(f'{_kernel_aot.__file__} was built on a CPU with instruction-set '
                      'extensions this one lacks and is ignored; rebuild it here with '
                      '`python -m wmr_formation_ros.core.warmup`', RuntimeWarning)
        return None
    return _kernel_aot


JIT = {}   # name: numba dispatcher, filled by :func:`jit` (tests compare it with the extension)
_JITTED = None
_AOT = _load_aot()
if _AOT is not None:
    for _name in PUBLIC:
        globals()[_name] = getattr(_AOT, _name)
    BACKEND = 'aot'
else:
    BACKEND = 'jit' if jit() else 'python'
COMPILED = BACKEND != 'python'


def batch_function(parallel):
    """
    Return the closed-loop batch kernel: :data:`run_batch` (robots over the cores) or serial.

    Under the extension the parallel variant is compiled with numba on first use
    (from its cache); without numba the serial entry point runs instead.
    """
    if parallel and jit():
        return globals()['run_batch']
    return globals()['run_batch_serial']


def team_function(parallel):
    """Return the coupled batch kernel: :data:`run_team` (members over the cores) or serial."""
    if parallel and jit():
        return globals()['run_team']
    return globals()['run_team_serial']
