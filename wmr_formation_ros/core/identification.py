"""
Identification of the robot model (1), (6)-(7), (57)-(58) from poses and wheel voltages.

What the data can tell
----------------------
With the wheel voltages ``u`` as input and the pose ``p`` as output, (1) has no
parameter and (6)-(7) with the mapped friction (57) and disturbance (58) read, per row
of the pseudo-velocity ``v = (v_1, v_2)`` (``F_bar`` and ``tau_bar_d`` mapped by
``G^T B = B_bar``, docs/paper_notes.md item 3)::

    m v1' = K1/r (u_R + u_L) - 2 K2/r^2 v1 - m_c d v2^2 - [F_bar + tau_bar_d]_1
    I v2' = K1 b/r (u_R - u_L) - 2 b^2 K2/r^2 v2 + m_c d v1 v2 - [F_bar + tau_bar_d]_2

Dividing each row by ``K1/r`` leaves the motion unchanged, so only these combinations
are identifiable: ``m r/K1`` and ``I r/K1`` (voltage per acceleration),
``2 K2/(r K1) = 2 n K_b/r`` (back-EMF voltage per speed), ``b`` (the angular row's
damping-to-gain ratio over the linear row's), ``m_c d r/K1`` and the friction
coefficients over ``K1`` (``c_v/K1``, ``c_c/K1``).  Not identifiable from pose and
voltage, and therefore held at their nominal values:

* the common scale ``K1 = n K_tau / R_a`` (doubling it, the masses, inertias and
  friction together gives the same motion): ``n``, ``K_tau``, ``R_a`` are fixed, and
  the estimates of ``m``, ``I``, ``m_c d`` and friction are in units of the nominal
  ``K1``;
* the wheel radius ``r`` (only ``K1/r`` and ``n K_b / r`` appear): fixed, ``K_b``
  estimated;
* the split of the totals: only ``m = m_c + 2 m_w`` and ``I = I_c + 2 I_m + m_c d^2 +
  2 m_w b^2`` act, so ``m_w``, ``I_m`` are fixed and ``m_c``, ``I_c`` follow from the
  totals; ``d`` follows from ``m_c d`` and ``m_c``;
* ``L_a`` (neglected by (4)) and the disturbance (58), a known input with the
  configured ``plant.disturbance_*``.

The estimated vector is therefore :data:`ESTIMATED` = ``(m, I, K_b, b, d,
friction_viscous, friction_coulomb)`` with the fixed parameters at nominal (``d`` stands
for the coupling ``m_c d`` given ``m_c``; held at nominal, it keeps the geometry's
value); the map to the identifiable combinations is :func:`combinations`.

How it is fitted
----------------
By simulation error, not by differentiating poses: the record is cut into segments of
``segment_s`` seconds; each segment is simulated with the plant of
:class:`core.plant.TeamPlant` (the simulator's integrator, zero-order hold of the
recorded voltages, saturation) from its own initial pose and velocity, which are
unknowns of the fit beside the parameters (multiple shooting without continuity
constraints: an error in one segment does not propagate).  The residuals are the pose
errors at every sample, position over ``sigma_position`` and heading (wrapped) over
``sigma_heading``; ``scipy.optimize.least_squares`` (trust region reflective, sparse
finite-difference Jacobian: a segment's initial state only moves that segment's
residuals) minimises their sum of squares.

Uncertainty: the parameter block of ``s^2 (J^T J)^-1`` at the optimum (initial states
marginalised), ``s^2`` the residual variance but at least 1 -- i.e. at least the
configured sensor noise, so a noise-free record does not claim infinite precision.
A parameter whose standard deviation exceeds ``unexcited_rel_std`` of its value is
reported as not excited by the data and the fit is repeated with it held at nominal
(a straight run says nothing about the inertia ``I``); in the repeated fits only a
parameter beyond twice the bound is dropped too.

"""

from dataclasses import dataclass, field, replace

import numpy as np

from .plant import TeamPlant

ESTIMATED = ('m', 'I', 'K_b', 'b', 'd', 'friction_viscous', 'friction_coulomb')
UNITS = {'m': 'kg', 'I': 'kg m^2', 'K_b': 'V s/rad', 'b': 'm', 'd': 'm',
         'friction_viscous': '(57) coeff.', 'friction_coulomb': '(57) coeff.'}
DESCRIPTION = {
    'm': 'total mass m = m_c + 2 m_w (in units of the nominal K1)',
    'I': 'total inertia I = I_c + 2 I_m + m_c d^2 + 2 m_w b^2 (units of nominal K1)',
    'K_b': 'back-EMF constant (with the nominal n and r)',
    'b': 'half distance between the wheels',
    'd': 'centre of mass ahead of the axle (the coupling m_c d of (7), with m_c)',
    'friction_viscous': 'viscous coefficient of (57) (units of nominal K1)',
    'friction_coulomb': 'Coulomb coefficient of (57) (units of nominal K1)',
}
FIXED = ('r', 'n', 'R_a', 'K_tau', 'L_a', 'm_w', 'I_m')
UNEXCITED_REL_STD = 0.1
# Finite-difference step (scipy: diff_step * max(1, |x|), i.e. absolute for parameters
# below 1 -- 4 % of K_b): large enough that a Coulomb sgn(v) of (57) switching one substep
# earlier or later (a jump) does not dominate the derivative.  Known limit: on Scenario 1
# the fit can stop early (true parameters with a lower cost); 1e-2 or parameters
# normalised by their nominal magnitude change which borderline parameters are flagged
# (measured, docs in README "From a bag to a model"); an analytic sensitivity is open.
DIFF_STEP = 1e-3


def wrap(angle):
    """Wrap angles to ``[-pi, pi)``."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def parameter_vector(robot, options):
    """
    Return the estimated vector :data:`ESTIMATED` of a model.

    Parameters
    ----------
    robot : RobotParameters
        Physical parameters.
    options : PlantOptions
        Plant options (friction coefficients).

    Returns
    -------
    ndarray, shape (7,)
        ``(m kg, I kg m^2, K_b V s/rad, b m, d m, viscous, Coulomb)``.

    """
    return np.array([robot.m, robot.inertia, robot.K_b, robot.b, robot.d,
                     options.friction_viscous, options.friction_coulomb])


def with_parameters(theta, robot, options, validate=True):
    """
    Return ``(robot, options)`` with the estimated vector ``theta`` substituted.

    The fixed parameters (:data:`FIXED`) keep the values of ``robot``; ``m_c = m - 2
    m_w``, ``I_c = I - 2 I_m - m_c d^2 - 2 m_w b^2``.

    Parameters
    ----------
    theta : array_like, shape (7,)
        Estimated vector in the order of :data:`ESTIMATED`.
    robot : RobotParameters
        Nominal robot (source of the fixed parameters).
    options : PlantOptions
        Nominal plant options (integrator, step, force map, disturbance kept).
    validate : bool
        Raise ValueError when ``m_c``, ``I_c``, ``K_b``, ``b`` would not be positive.

    """
    m, inertia, K_b, b, d, viscous, coulomb = (float(x) for x in theta)
    m_c = m - 2.0 * robot.m_w
    I_c = inertia - 2.0 * robot.I_m - m_c * d ** 2 - 2.0 * robot.m_w * b ** 2
    if validate:
        for name, value in (('m_c', m_c), ('I_c', I_c), ('K_b', K_b), ('b', b)):
            if not value > 0.0:
                raise ValueError(f'identified robot.{name} = {value:.4g} is not positive')
    return (replace(robot, m_c=m_c, d=d, I_c=I_c, K_b=K_b, b=b),
            replace(options, friction_viscous=viscous, friction_coulomb=coulomb))


def combinations(robot, options):
    """
    Return the identifiable combinations of (6)-(7), (57) (invariant to the scale ``K1``).

    Returns
    -------
    dict
        ``input_gain_linear`` ``K1/(r m)`` (m/s^2 per V of ``u_R + u_L``),
        ``input_gain_angular`` ``K1 b/(r I)`` (rad/s^2 per V of ``u_R - u_L``),
        ``damping_linear`` ``2 K2/(r^2 m)`` and ``damping_angular`` ``2 b^2 K2/(r^2 I)``
        (1/s), ``coupling_linear`` ``m_c d/m`` and ``coupling_angular`` ``m_c d/I``,
        ``viscous_per_K1`` and ``coulomb_per_K1`` (friction over ``K1``).

    """
    r, K1, K2 = robot.r, robot.K1, robot.K2
    m, inertia, mcd = robot.m, robot.inertia, robot.m_c * robot.d
    return {'input_gain_linear': K1 / (r * m), 'input_gain_angular': K1 * robot.b / (r * inertia),
            'damping_linear': 2.0 * K2 / (r ** 2 * m),
            'damping_angular': 2.0 * robot.b ** 2 * K2 / (r ** 2 * inertia),
            'coupling_linear': mcd / m, 'coupling_angular': mcd / inertia,
            'viscous_per_K1': options.friction_viscous / K1,
            'coulomb_per_K1': options.friction_coulomb / K1}


def smoothed_velocity(t, pose, half_width=4):
    """
    Body velocity ``(v_1, v_2)`` from poses by a local least-squares slope.

    The slope of ``x``, ``y`` and the unwrapped ``phi`` over ``2 half_width + 1``
    samples (fewer at the ends), then ``v_1 = cos(phi) x' + sin(phi) y'``,
    ``v_2 = phi'`` -- used only as initial guesses and re-anchoring states.

    Parameters
    ----------
    t : ndarray, shape (K,)
        Sample times, s.
    pose : ndarray, shape (K, 3)
        Poses ``(x, y, phi)``, m and rad.
    half_width : int
        Samples on each side of the window.

    Returns
    -------
    ndarray, shape (K, 2)
        m/s and rad/s.

    """
    q = np.array(pose, dtype=float)
    q[:, 2] = np.unwrap(q[:, 2])
    n = len(t)
    slope = np.zeros((n, 3))
    for k in range(n):
        lo, hi = max(0, k - half_width), min(n, k + half_width + 1)
        tt = t[lo:hi] - np.mean(t[lo:hi])
        den = tt @ tt
        if den > 0.0:
            slope[k] = tt @ (q[lo:hi] - np.mean(q[lo:hi], axis=0)) / den
    c, s = np.cos(q[:, 2]), np.sin(q[:, 2])
    return np.stack([c * slope[:, 0] + s * slope[:, 1], slope[:, 2]], axis=1)


@dataclass
class Segment:
    """One piece of a record: ``n`` held voltages and the ``n + 1`` poses around them."""

    robot: str
    start: int            # index of the first sample in the record
    t0: float             # s, plant time (for the disturbance (58)) of the first sample
    dt: np.ndarray        # (n,) s, duration of each held voltage
    u: np.ndarray         # (n, 2) V, recorded wheel voltages (right, left)
    pose: np.ndarray      # (n + 1, 3) recorded poses
    v0: np.ndarray        # (2,) initial velocity guess

    @property
    def steps(self):
        """Return the number of held voltages."""
        return len(self.dt)


def make_segments(t, pose, u, segment_s, robot='', plant_t0=0.0, min_steps=5):
    """
    Cut one robot's record into consecutive segments of about ``segment_s`` seconds.

    Samples with a non-finite pose or voltage end a segment; shorter pieces than
    ``min_steps`` are dropped.

    Parameters
    ----------
    t : ndarray, shape (K,)
        Sample times, s.
    pose : ndarray, shape (K, 3)
        Recorded poses.
    u : ndarray, shape (K, 2)
        Voltage held from sample k to k + 1.
    segment_s : float
        Segment length, s.
    robot : str
        Robot name kept in the segments.
    plant_t0 : float
        Plant time of ``t = 0`` (the disturbance (58) is a function of time).
    min_steps : int
        Shortest segment kept, in samples.

    """
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        return []
    period = float(np.median(np.diff(t)))
    steps = max(min_steps, int(round(segment_s / period)))
    ok = np.all(np.isfinite(pose), axis=1)
    ok_u = np.all(np.isfinite(u), axis=1)
    velocity = smoothed_velocity(t, np.where(ok[:, None], pose, 0.0))
    out = []
    k = 0
    while k < len(t) - 1:
        stop = k
        while stop < min(k + steps, len(t) - 1) and ok[stop] and ok_u[stop] and ok[stop + 1]:
            stop += 1
        if stop - k >= min_steps:
            out.append(Segment(robot, k, plant_t0 + t[k], np.diff(t[k:stop + 1]),
                               np.array(u[k:stop]), np.array(pose[k:stop + 1]),
                               velocity[k].copy()))
        k = max(stop, k + 1)
    return out


def simulate_segment(robot, options, voltage_limit, segment, p0=None, v0=None):
    """
    Simulate one segment with :class:`TeamPlant`; returns poses (n + 1, 3) and v (n + 1, 2).

    ``p0`` defaults to the recorded first pose and ``v0`` to the segment's guess.
    """
    p0 = segment.pose[0] if p0 is None else p0
    plant = TeamPlant(robot, options, np.asarray(p0, dtype=float).reshape(1, 3),
                      voltage_limit)
    plant.v[0] = segment.v0 if v0 is None else v0
    plant.t = segment.t0
    poses = np.empty((segment.steps + 1, 3))
    vel = np.empty((segment.steps + 1, 2))
    poses[0], vel[0] = plant.p[0], plant.v[0]
    for k in range(segment.steps):
        plant.advance(segment.u[k:k + 1], segment.dt[k])
        poses[k + 1], vel[k + 1] = plant.p[0], plant.v[0]
    return poses, vel


def disturbance_voltage(robot, options, t0, t1):
    """
    Wheel voltages equivalent to the disturbance (58) averaged over ``[t0, t1]``.

    ``tau_d = A sin(w t) (1, 1)`` enters (6) as ``force_map (1, 1) tau_d``; the voltage
    ``u_d`` with ``K1 B_bar u_d = -force_map (1, 1) tau_d`` has the same effect (for the
    ``derived`` map ``u_d = -tau_d / K1 (1, 1)``).  Used to batch segments that start at
    different times in one :class:`TeamPlant` (one clock) without disturbance.

    Parameters
    ----------
    robot : RobotParameters
        Robot (``K1``, ``B_bar``, force map).
    options : PlantOptions
        Disturbance amplitude and frequency, force map.
    t0, t1 : ndarray, shape (S,)
        Step start and end times, s.

    Returns
    -------
    ndarray, shape (S, 2)
        V.

    """
    from .model import force_map_matrix
    t0, t1 = np.asarray(t0, dtype=float), np.asarray(t1, dtype=float)
    w, amp = options.disturbance_frequency, options.disturbance_amplitude
    if w > 0.0:
        mean = (np.cos(w * t0) - np.cos(w * t1)) / (w * (t1 - t0))
    else:
        mean = np.sin(w * t0)
    direction = np.linalg.solve(robot.K1 * robot.B_bar,
                                force_map_matrix(robot, options.force_map) @ np.ones(2))
    return -amp * mean[:, None] * direction


def simulate_segments(robot, options, voltage_limit, segments, p0=None, v0=None):
    """
    Simulate several segments at once; returns a list of poses ``(n_j + 1, 3)``.

    When all segments share one sampling period the segments are the rows of one
    :class:`TeamPlant` without disturbance, the disturbance (58) entering as the
    equivalent voltage of :func:`disturbance_voltage` (exact up to its variation
    within one period); otherwise each is simulated on its own
    (:func:`simulate_segment`).

    Parameters
    ----------
    robot : RobotParameters
        Robot model.
    options : PlantOptions
        Integrator, step, force map, friction, disturbance.
    voltage_limit : float
        V, saturation of the recorded voltages.
    segments : list of Segment
        Segments to simulate.
    p0 : ndarray, shape (S, 3), optional
        Initial poses (default: the recorded first poses).
    v0 : ndarray, shape (S, 2), optional
        Initial velocities (default: the segments' guesses).

    """
    p0 = np.array([s.pose[0] for s in segments]) if p0 is None else np.asarray(p0, float)
    v0 = np.array([s.v0 for s in segments]) if v0 is None else np.asarray(v0, float)
    period = segments[0].dt[0]
    if not all(np.allclose(s.dt, period, rtol=1e-6, atol=0.0) for s in segments):
        return [simulate_segment(robot, options, voltage_limit, s, p, v)[0]
                for s, p, v in zip(segments, p0, v0)]
    steps = max(s.steps for s in segments)
    u = np.zeros((len(segments), steps, 2))
    t_start = np.zeros((len(segments), steps))
    for j, s in enumerate(segments):
        u[j, :s.steps] = np.clip(s.u, -voltage_limit, voltage_limit)
        t_start[j] = s.t0 + period * np.arange(steps)
    u += disturbance_voltage(robot, options, t_start.ravel(), t_start.ravel() + period
                             ).reshape(u.shape)
    calm = replace(options, disturbance_amplitude=0.0)
    plant = TeamPlant(robot, calm, p0, np.inf)
    plant.v[:] = v0
    out = np.empty((steps + 1,) + p0.shape)
    out[0] = plant.p
    for k in range(steps):
        plant.advance(u[:, k], period)
        out[k + 1] = plant.p
    return [out[:s.steps + 1, j] for j, s in enumerate(segments)]


def pose_error(simulated, recorded):
    """Return ``simulated - recorded`` with the heading difference wrapped; (..., 3)."""
    d = np.asarray(simulated, dtype=float) - recorded
    d[..., 2] = wrap(d[..., 2])
    return d


@dataclass
class Fit:
    """Result of :func:`identify`: estimates, uncertainty, excitation and residuals."""

    names: tuple
    nominal: np.ndarray          # (7,) nominal estimated vector
    estimate: np.ndarray         # (7,) estimate (nominal where not excited)
    std: np.ndarray              # (7,) standard deviation (NaN where held)
    free: np.ndarray             # (7,) bool, estimated in the final fit
    unexcited: list              # names held at nominal because the data do not excite them
    first_stage_rel_std: np.ndarray   # (7,) std / |value| with every parameter free
    rms_position: float          # m, rms position residual of the final fit
    rms_heading: float           # rad, rms heading residual
    rms_position_nominal: float  # m, the same with the nominal parameters (fitted states)
    segments: list
    initial_states: np.ndarray   # (S, 5) fitted p0, v0 per segment
    cost: float
    nfev: int
    extra: dict = field(default_factory=dict)

    @property
    def rel_std(self):
        """Return ``std / |estimate|``."""
        return self.std / np.abs(self.estimate)

    def as_dict(self):
        """JSON-able summary."""
        rows = {}
        for i, name in enumerate(self.names):
            rows[name] = {'nominal': float(self.nominal[i]), 'estimate': float(self.estimate[i]),
                          'std': None if not np.isfinite(self.std[i]) else float(self.std[i]),
                          'estimated': bool(self.free[i]),
                          'excited': name not in self.unexcited,
                          'first_stage_rel_std': float(self.first_stage_rel_std[i]),
                          'unit': UNITS[name]}
        return {'parameters': rows, 'unexcited': list(self.unexcited),
                'rms_position_m': self.rms_position, 'rms_heading_rad': self.rms_heading,
                'rms_position_nominal_m': self.rms_position_nominal,
                'segments': len(self.segments),
                'samples': int(sum(s.steps + 1 for s in self.segments)),
                'function_evaluations': self.nfev, **self.extra}


class _Problem:
    """Residuals of a set of segments as a function of (free parameters, initial states)."""

    def __init__(self, segments, robot, options, voltage_limit, free, theta_fixed, sigma):
        self.segments, self.robot, self.options = segments, robot, options
        self.voltage_limit = voltage_limit
        self.free = np.asarray(free, dtype=bool)
        self.theta_fixed = np.asarray(theta_fixed, dtype=float)
        self.weights = 1.0 / np.array([sigma[0], sigma[0], sigma[1]])
        self.nf = int(self.free.sum())
        self.rows = [3 * (s.steps + 1) for s in segments]

    def theta(self, x):
        theta = self.theta_fixed.copy()
        theta[self.free] = x[:self.nf]
        return theta

    def simulate(self, x):
        robot, options = with_parameters(self.theta(x), self.robot, self.options,
                                         validate=False)
        ic = x[self.nf:].reshape(-1, 5)
        return simulate_segments(robot, options, self.voltage_limit, self.segments,
                                 ic[:, :3], ic[:, 3:])

    def residuals(self, x):
        res = [(pose_error(sim, seg.pose) * self.weights).ravel()
               for sim, seg in zip(self.simulate(x), self.segments)]
        r = np.concatenate(res)
        return np.where(np.isfinite(r), r, 1e6)

    def sparsity(self):
        from scipy.sparse import lil_matrix
        n = self.nf + 5 * len(self.segments)
        pattern = lil_matrix((sum(self.rows), n), dtype=int)
        pattern[:, :self.nf] = 1
        row = 0
        for j, rows in enumerate(self.rows):
            pattern[row:row + rows, self.nf + 5 * j:self.nf + 5 * j + 5] = 1
            row += rows
        return pattern

    def scale(self):
        """Typical magnitudes of the unknowns (parameters, then initial states)."""
        theta_scale = np.maximum(np.abs(self.theta_fixed[self.free]), 1e-3)
        return np.concatenate([theta_scale] + [np.array([3e-3, 3e-3, 5e-3, 0.05, 0.05])]
                              * len(self.segments))

    def solve(self, x0, max_nfev=200):
        from scipy.optimize import least_squares
        lower = np.full(len(x0), -np.inf)
        upper = np.full(len(x0), np.inf)
        lo_theta = np.array([2.0 * self.robot.m_w + 1e-3, 1e-4, 1e-6, 1e-3, -np.inf, 0.0, 0.0])
        lower[:self.nf] = lo_theta[self.free]
        x0 = np.where(x0 > lower, x0, np.where(np.isfinite(lower), lower + 1e-9, x0))
        return least_squares(self.residuals, x0, jac_sparsity=self.sparsity(),
                             x_scale=self.scale(), bounds=(lower, upper), method='trf',
                             max_nfev=max_nfev, xtol=1e-8, ftol=1e-8, gtol=1e-8,
                             diff_step=DIFF_STEP)

    def covariance(self, solution):
        """
        Parameter block of ``s^2 (J^T J)^-1`` (``s^2 >= 1``) and the residual variance.

        Inverted in scaled coordinates (columns of J times :meth:`scale`), so the
        many-decade spread of the unknowns' magnitudes does not reach the inversion.
        """
        J = solution.jac.toarray() if hasattr(solution.jac, 'toarray') else solution.jac
        dof = max(1, J.shape[0] - J.shape[1])
        s2 = 2.0 * solution.cost / dof
        scale = self.scale()
        Js = J * scale
        cov_s = np.linalg.pinv(Js.T @ Js, rcond=1e-13, hermitian=True)
        cov = (cov_s * np.outer(scale, scale))[:self.nf, :self.nf] * max(s2, 1.0)
        return cov, s2


def _initial_states(segments):
    return np.concatenate([np.concatenate([s.pose[0], s.v0]) for s in segments])


def _rms(problem, x):
    errs = np.concatenate([pose_error(sim, seg.pose) for sim, seg in
                           zip(problem.simulate(x), problem.segments)])
    return (float(np.sqrt(np.mean(np.sum(errs[:, :2] ** 2, axis=1)))),
            float(np.sqrt(np.mean(errs[:, 2] ** 2))))


def identify(segments, robot, options, voltage_limit, sigma=(0.003, 0.005),
             unexcited_rel_std=UNEXCITED_REL_STD, fixed=(), max_nfev=200):
    """
    Estimate :data:`ESTIMATED` from recorded segments by simulation error.

    Every parameter free first; then the parameters whose standard deviation exceeds
    ``unexcited_rel_std`` of their value are held at nominal and the rest is fitted
    again, until no estimated parameter's relative std exceeds twice that bound.

    Parameters
    ----------
    segments : list of Segment
        From :func:`make_segments`, one or several robots (pooled: one parameter set).
    robot : RobotParameters
        Nominal robot: initial guess and the fixed parameters.
    options : PlantOptions
        Nominal plant options: integrator, step, force map, disturbance; friction as
        initial guess.
    voltage_limit : float
        V, saturation applied to the recorded voltages (as the simulator does).
    sigma : (float, float)
        Pose noise (m, rad) weighting position against heading residuals.
    unexcited_rel_std : float
        Relative standard deviation above which a parameter counts as not excited.
    fixed : sequence of str
        Names of :data:`ESTIMATED` held at nominal from the start.
    max_nfev : int
        Function evaluations per least-squares solve.

    Returns
    -------
    Fit

    """
    if not segments:
        raise ValueError('no usable segment (poses and voltages finite) in the record')
    nominal = parameter_vector(robot, options)
    names = ESTIMATED
    free = np.array([n not in fixed for n in names])
    states = _initial_states(segments)
    nominal_problem = _Problem(segments, robot, options, voltage_limit, np.zeros(7, bool),
                               nominal, sigma)
    rms_nominal = _rms(nominal_problem, states)[0]
    unexcited, stages, rel1, theta1 = [], [], None, None
    x0 = np.concatenate([nominal[free], states])
    while True:   # fit; hold the worst-determined parameters at nominal; until all are
        problem = _Problem(segments, robot, options, voltage_limit, free, nominal, sigma)
        solution = problem.solve(x0, max_nfev)
        stages.append((int(solution.nfev), int(solution.njev)))
        cov, _s2 = problem.covariance(solution)
        theta = problem.theta(solution.x)
        rel = np.full(7, np.inf)
        rel[free] = np.sqrt(np.diag(cov)) / np.maximum(np.abs(theta[free]), 1e-12)
        if rel1 is None:
            rel1, theta1 = rel.copy(), theta.copy()
        # after the full fit, a parameter is only dropped if it got clearly worse (2x):
        # holding a borderline parameter at a wrong nominal value biases the others
        limit = unexcited_rel_std * (1.0 if len(stages) == 1 else 2.0)
        poor = free & ~(rel <= limit)
        if not poor.any():
            break
        unexcited += [n for n, p in zip(names, poor) if p]
        free = free & ~poor
        x0 = np.concatenate([theta[free], solution.x[problem.nf:]])
    final_free = free
    nfev = sum(n for n, _j in stages)
    estimate = problem.theta(solution.x)
    std = np.full(7, np.nan)
    std[final_free] = np.sqrt(np.diag(cov))
    rms_pos, rms_head = _rms(problem, solution.x)
    states = solution.x[problem.nf:].reshape(-1, 5)
    return Fit(names, nominal, estimate, std, final_free, unexcited, rel1, rms_pos, rms_head,
               rms_nominal, list(segments), states, float(solution.cost), int(nfev),
               {'stages_nfev_njev': stages, 'first_stage_estimate': theta1.tolist()})


def bootstrap(fit, robot, options, voltage_limit, resamples, sigma=(0.003, 0.005), seed=0,
              max_nfev=100):
    """
    Estimate the standard deviations by resampling the segments with replacement.

    Each resample refits the parameters :func:`identify` estimated (the others stay at
    nominal) from its estimate and the segments' fitted initial states.

    Parameters
    ----------
    fit : Fit
        Result of :func:`identify`.
    robot : RobotParameters
        Nominal robot, as given to :func:`identify`.
    options : PlantOptions
        Nominal plant options, as given to :func:`identify`.
    voltage_limit : float
        V, saturation of the recorded voltages.
    resamples : int
        Number of refits.
    sigma : (float, float)
        Pose noise (m, rad), as given to :func:`identify`.
    seed : int
        Seed of the resampling.
    max_nfev : int
        Function evaluations per refit.

    Returns
    -------
    ndarray, shape (7,)
        Bootstrap standard deviation (NaN where held at nominal).

    """
    rng = np.random.default_rng(seed)
    nominal = fit.nominal.copy()
    nominal[fit.free] = fit.estimate[fit.free]
    estimates = []
    for _ in range(int(resamples)):
        pick = rng.integers(0, len(fit.segments), len(fit.segments))
        problem = _Problem([fit.segments[j] for j in pick], robot, options, voltage_limit,
                           fit.free, fit.nominal, sigma)
        x0 = np.concatenate([fit.estimate[fit.free], fit.initial_states[pick].ravel()])
        estimates.append(problem.theta(problem.solve(x0, max_nfev).x))
    out = np.full(7, np.nan)
    if len(estimates) > 1:
        out[fit.free] = np.std(np.array(estimates)[:, fit.free], axis=0, ddof=1)
    return out


def parity(t, pose, u, robot, options, voltage_limit, horizons, plant_t0=0.0,
           velocity=None):
    """
    Open-loop replay of recorded voltages, re-anchored on the record every horizon.

    For each horizon ``H`` the record is cut into consecutive windows of ``H``; each
    window starts from the recorded pose and the smoothed velocity
    (:func:`smoothed_velocity`) and is simulated with the recorded voltages.

    Parameters
    ----------
    t : ndarray, shape (K,)
        Sample times, s.
    pose : ndarray, shape (K, 3)
        Recorded poses of one robot.
    u : ndarray, shape (K, 2)
        Recorded voltages, V.
    robot : RobotParameters
        Robot model.
    options : PlantOptions
        Plant options of the model.
    voltage_limit : float
        V, saturation of the recorded voltages.
    horizons : sequence of float
        Re-anchoring horizons, s.
    plant_t0 : float
        Plant time of ``t = 0``, s.
    velocity : ndarray, shape (K, 2), optional
        Anchoring velocities (default: :func:`smoothed_velocity` of ``pose``).

    Returns
    -------
    dict
        Per horizon (key ``f'{H:g}'``): ``windows``, ``final_position_error_mean_m``,
        ``final_position_error_max_m`` (at the end of each window),
        ``rms_position_error_m`` (over all samples), ``final_heading_error_mean_rad``;
        and ``trace``: ``{H: (K,) position error with anchors every H}``.

    """
    t = np.asarray(t, dtype=float)
    velocity = smoothed_velocity(t, pose) if velocity is None else velocity
    period = float(np.median(np.diff(t)))
    report, traces = {}, {}
    for horizon in horizons:
        steps = max(1, int(round(horizon / period)))
        trace = np.full(len(t), np.nan)
        finals, heads, alls = [], [], []
        for k in range(0, len(t) - steps, steps):
            window = slice(k, k + steps + 1)
            if not (np.all(np.isfinite(pose[window])) and np.all(np.isfinite(u[k:k + steps]))):
                continue
            seg = Segment('', k, plant_t0 + t[k], np.diff(t[window]), u[k:k + steps],
                          pose[window], velocity[k])
            sim = simulate_segment(robot, options, voltage_limit, seg)[0]
            err = pose_error(sim, seg.pose)
            dist = np.hypot(err[:, 0], err[:, 1])
            trace[window] = dist
            finals.append(dist[-1])
            heads.append(abs(err[-1, 2]))
            alls.append(dist[1:])
        key = f'{horizon:g}'
        if not finals:
            report[key] = {'windows': 0}
            continue
        alls = np.concatenate(alls)
        report[key] = {'windows': len(finals),
                       'final_position_error_mean_m': float(np.mean(finals)),
                       'final_position_error_max_m': float(np.max(finals)),
                       'rms_position_error_m': float(np.sqrt(np.mean(alls ** 2))),
                       'final_heading_error_mean_rad': float(np.mean(heads))}
        traces[key] = trace
    return report, traces
