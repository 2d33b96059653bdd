"""
Safety filter between robots and against the arena's walls (control barrier functions).

The formation law (33) tracks every slot on its own; nothing in it keeps two robots
apart.  This filter sits between the law and the motors: it changes the voltages as
little as possible so that the *protected point* of each robot,
``c = p + l (cos phi, sin phi)`` (``l = safety.lookahead``; unlike the axle centre it is
fully actuated), keeps ``|c_i - c_j| >= D + 2 l`` from every neighbour (hence
``|p_i - p_j| >= D = safety.min_distance``) and ``safety.wall_distance + l`` from every
wall of ``safety.arena``, and the voltages stay within ``voltage_limit``.  The derivation,
what it does to the paper's stability argument and when filter and formation conflict
(deadlock) are in docs/paper_notes.md, "Safety filter".  The compiled kernel
(:func:`.kernel.safety_robot`, :func:`.kernel.track_neighbour`) is the one
implementation; the ROS follower and the offline batch both call it.

Parameters (``safety.*``; :data:`DEFAULTS`):

``enabled``         filter on (off in the paper variant: the paper has no such filter)
``min_distance``    m, D: the least centre-to-centre distance of two robots
``lookahead``       m, l > 0: the protected point's distance ahead of the axle centre
``rate``            1/s, lambda: the barrier's critically damped rate
                    (``h_dd + 2 lambda h_d + lambda^2 h >= 0``); larger brakes later
``share``           (0, 1]: the part of each pair's constraint this robot takes
                    (0.5: every robot filters; 1: neighbours may not filter)
``wall_distance``   m, least distance of the axle centre from a wall
``arena``           m, ``[x_min, x_max, y_min, y_max]`` or empty (no walls)
``tracker_alpha``, ``tracker_beta``
                    gains of the alpha-beta tracker of each neighbour's protected point
``range``           m, neighbours farther than this are ignored (and, over ROS, a stale
                    neighbour within it makes the follower fail safe)
``sidestep``        >= 0: right-hand tie-break; the filter prefers to turn this share of
                    the acceleration a neighbour blocks into one to the right of the
                    approach (0: plain least change; it never loosens a constraint)
``hold_adaptation`` pause the adaptive laws (31)-(32) in the period after one whose
                    command the filter changed (anti-windup: the law must not integrate
                    the error the filter makes)

The filter predicts the robot's acceleration from the follower's own model
(``robot.*``): ``v_dot = A u + f(v)``, ``A = K_1 M_bar^{-1} B_bar`` and ``f`` the
back-EMF and ``m_c d`` terms of (6) (:func:`drift_row`); friction and the disturbance
are what the margin and the rate absorb.
"""

from dataclasses import dataclass
import math

import numpy as np

from . import kernel as K

DEFAULTS = {
    'safety.enabled': False,
    'safety.min_distance': 0.5,
    'safety.lookahead': 0.1,
    'safety.rate': 8.0,
    'safety.share': 0.5,
    'safety.wall_distance': 0.25,
    'safety.arena': [],
    'safety.tracker_alpha': 0.5,
    'safety.tracker_beta': 0.15,
    'safety.range': 5.0,
    'safety.sidestep': 6.0,
    'safety.hold_adaptation': True,
}
"""Defaults of the ``safety.*`` parameters (the nodes' descriptors use them too)."""

STATUS_NAMES = {K.SAFETY_INACTIVE: 'inactive', K.SAFETY_FILTERED: 'filtered',
                K.SAFETY_NO_VOLTAGE_ROWS: 'filtered_over_voltage_limit',
                K.SAFETY_BRAKING: 'braking'}
"""The filter's status codes (``info[:, kernel.I_STATUS]``) by name."""


def _number(params, key, low, high, low_open=False):
    value = params.get(key, DEFAULTS[key])
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"parameter '{key}' must be a number, got {value!r}") from None
    ok = math.isfinite(value) and value <= high and (value > low if low_open else value >= low)
    if not ok:
        side = '>' if low_open else '>='
        raise ValueError(f"parameter '{key}' must be {side} {low:g} and <= {high:g}, "
                         f'got {value!r}')
    return value


@dataclass(frozen=True)
class SafetyOptions:
    """The ``safety.*`` parameters of one follower, validated (see the module's table)."""

    enabled: bool
    min_distance: float
    lookahead: float
    rate: float
    share: float
    wall_distance: float
    arena: tuple
    tracker_alpha: float
    tracker_beta: float
    neighbour_range: float   # parameter safety.range
    sidestep: float
    hold_adaptation: bool

    @classmethod
    def from_params(cls, params, prefix='safety.'):
        """Build from dotted parameters (missing ones take :data:`DEFAULTS`)."""
        if prefix != 'safety.':
            params = {'safety.' + k[len(prefix):]: v for k, v in params.items()
                      if k.startswith(prefix)}
        arena = params.get('safety.arena', DEFAULTS['safety.arena'])
        arena = tuple(float(a) for a in (arena if arena is not None else ()))
        if arena and (len(arena) != 4 or not all(math.isfinite(a) for a in arena)
                      or not (arena[0] < arena[1] and arena[2] < arena[3])):
            raise ValueError("parameter 'safety.arena' must be empty or "
                             f'[x_min, x_max, y_min, y_max] with x_min < x_max, y_min < y_max, '
                             f'got {list(arena)}')
        flags = {}
        for key in ('safety.enabled', 'safety.hold_adaptation'):
            flags[key] = params.get(key, DEFAULTS[key])
            if not isinstance(flags[key], (bool, np.bool_)):
                raise ValueError(f"parameter '{key}' must be true or false, got {flags[key]!r}")
        opts = cls(enabled=bool(flags['safety.enabled']),
                   min_distance=_number(params, 'safety.min_distance', 0.0, 100.0, True),
                   lookahead=_number(params, 'safety.lookahead', 0.0, 10.0, True),
                   rate=_number(params, 'safety.rate', 0.0, 100.0, True),
                   share=_number(params, 'safety.share', 0.0, 1.0, True),
                   wall_distance=_number(params, 'safety.wall_distance', 0.0, 100.0),
                   arena=arena,
                   tracker_alpha=_number(params, 'safety.tracker_alpha', 0.0, 1.0, True),
                   tracker_beta=_number(params, 'safety.tracker_beta', 0.0, 2.0, True),
                   neighbour_range=_number(params, 'safety.range', 0.0, 1e6, True),
                   sidestep=_number(params, 'safety.sidestep', 0.0, 10.0),
                   hold_adaptation=bool(flags['safety.hold_adaptation']))
        if arena:
            half = opts.wall_distance + opts.lookahead
            if arena[1] - arena[0] <= 2 * half or arena[3] - arena[2] <= 2 * half:
                raise ValueError("parameter 'safety.arena' is narrower than twice "
                                 f"'safety.wall_distance' + 'safety.lookahead' ({half:g} m)")
        return opts

    def row(self, robot=None):
        """
        Return this robot's row of the kernel's ``safety`` table (``kernel.SAFE_*``).

        ``robot`` (:class:`.model.RobotParameters`, the follower's ``robot.*``) gives
        the model terms of :func:`drift_row`; without it they are zero.
        """
        r = np.zeros(K.N_SAFETY)
        r[K.SAFE_ENABLED] = 1.0 if self.enabled else 0.0
        r[K.SAFE_MIN_DISTANCE] = self.min_distance
        r[K.SAFE_LOOKAHEAD] = self.lookahead
        r[K.SAFE_RATE] = self.rate
        r[K.SAFE_SHARE] = self.share
        r[K.SAFE_WALL] = self.wall_distance
        walls = self.arena or (-math.inf, math.inf, -math.inf, math.inf)
        r[K.SAFE_X_MIN:K.SAFE_Y_MAX + 1] = walls
        r[K.SAFE_ALPHA] = self.tracker_alpha
        r[K.SAFE_BETA] = self.tracker_beta
        r[K.SAFE_RANGE] = self.neighbour_range
        r[K.SAFE_SIDESTEP] = self.sidestep
        r[K.SAFE_HOLD_ADAPTATION] = 1.0 if self.hold_adaptation else 0.0
        if robot is not None:
            r[K.SAFE_EMF1:K.SAFE_COR2 + 1] = drift_row(robot)
        return r


def drift_row(robot):
    """
    Model terms of ``v_dot = A u + f(v)`` the filter predicts with, from (6) and the motors.

    ``f = (-e_1 v_1 - c_1 v_2^2, -e_2 v_2 + c_2 v_1 v_2)`` with the back-EMF
    ``e_1 = 2 K_2 / (r^2 m)``, ``e_2 = 2 b^2 K_2 / (r^2 I)`` and ``c_1 = m_c d / m``,
    ``c_2 = m_c d / I``; returns ``(e_1, e_2, c_1, c_2)`` (the ``SAFE_EMF*``,
    ``SAFE_COR*`` columns).
    """
    r = robot
    emf = 2.0 * r.K2 / r.r ** 2
    return (emf / r.m, emf * r.b ** 2 / r.inertia, r.m_c * r.d / r.m, r.m_c * r.d / r.inertia)


class NeighbourTracks:
    """
    Tracked protected points of a follower's neighbours (``kernel.track_neighbour``).

    ``points`` (M, 4) = ``(c, c_dot)`` per neighbour, NaN until it was first heard.
    """

    def __init__(self, count, options):
        """Track ``count`` neighbours with the tracker gains of ``options``."""
        self.options = options
        self.points = np.full((count, 4), np.nan)
        self.stamps = np.full(count, np.nan)

    def update(self, j, x, y, yaw, stamp):
        """Fold neighbour ``j``'s measured pose taken at ``stamp`` (s) into its track."""
        o = self.options
        m0, m1 = K.protected_point(x, y, yaw, o.lookahead)
        dt = stamp - self.stamps[j] if math.isfinite(self.stamps[j]) else 0.0
        K.track_neighbour(self.points, j, m0, m1, dt, o.tracker_alpha, o.tracker_beta)
        self.stamps[j] = stamp

    def predicted(self, stamp, out):
        """Write every track extrapolated to ``stamp`` into ``out`` (M, 4); return it."""
        out[...] = self.points
        lead = np.where(np.isfinite(self.stamps), stamp - self.stamps, 0.0)
        out[:, 0:2] += self.points[:, 2:4] * lead[:, None]
        return out

    def forget(self, j):
        """Drop neighbour ``j``'s track (it restarts at its next pose)."""
        self.points[j] = np.nan
        self.stamps[j] = np.nan


class SafetyFilter:
    """
    The filter for one robot (or a team) after :meth:`.FormationController.compute`.

    It pauses the controller's adaptation (its ``state``) after a filtered period.

    ``apply(inputs, outputs, neighbours)`` filters ``outputs[:, O_U:O_U + 2]`` in
    place from the controller's kernel rows and the neighbours' tracked points
    ``(N, M, 4)``; returns ``info`` (N, ``kernel.N_INFO``).
    """

    def __init__(self, options, controller, neighbours):
        """Filter the robots of ``controller`` (a FormationController), ``neighbours`` each."""
        self.controller = controller
        n = controller.n
        self.options = options
        self.table = np.ascontiguousarray(np.tile(options.row(controller.nominal), (n, 1)))
        self.gains = controller.table
        self.count = np.full(n, int(neighbours), dtype=np.int64)
        self.info = np.zeros((n, K.N_INFO))

    def apply(self, inputs, outputs, neighbours):
        """Filter the voltages in ``outputs`` in place; return the per-robot info rows."""
        K.safety_step(inputs, outputs, self.gains, self.table,
                      np.ascontiguousarray(neighbours, dtype=float), self.count, self.info,
                      self.controller.state)
        return self.info
