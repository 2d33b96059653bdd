"""
Diagnostics interface of the follower controller (docs/diagnostics.md); no ROS import.

Each follower publishes, once per processed pose:

* ``/<robot>/controller_state`` (``std_msgs/Float64MultiArray``, reliable, volatile,
  keep last 10 -- the ``qos.VOLTAGES`` profile): the numbers of
  :data:`CONTROLLER_STATE_FIELDS`, in that order, ``layout`` left empty;
* ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``, default QoS, throttled to
  about 1 Hz): one status named :func:`status_name`, level :data:`OK`, :data:`WARN`
  (a wheel voltage saturates) or :data:`ERROR` (fail-safe: zero voltages because the
  pose or the reference is rejected or missing), key-values :data:`DIAGNOSTIC_KEYS`.

:func:`pack_state` builds the array, :func:`unpack_state` reads it back; the bag
tools (:mod:`wmr_formation_ros.records.bag`) turn the rows into the series of
:func:`wmr_formation_ros.core.simulation.simulate`.
"""

from enum import Enum
import os
from pathlib import Path

import numpy as np

from . import contract

CONTROLLER_STATE_FIELDS = (
    't',            # s, stamp of the pose this step answered (header stamp, sim or wall)
    'e1', 'e2',     # m, measured formation error z(p_measured) - z_d (controller's view)
    'z_dot_hat1', 'z_dot_hat2',   # m/s, observer estimate of the output rate
    'v1_hat', 'v2_hat',           # m/s, rad/s, estimated body velocity
    'w1_norm', 'w2_norm',         # norms of the NN weights
    'alpha_m1', 'alpha_m2',       # robust-term estimates alpha_M
    'u_r_cmd', 'u_l_cmd',         # V, commanded voltages before saturation
    'u_r', 'u_l',                 # V, published (saturated) voltages
    'failsafe',                   # 1.0 when zero voltages were sent instead of the law
)
INDEX = {name: i for i, name in enumerate(CONTROLLER_STATE_FIELDS)}
SIZE = len(CONTROLLER_STATE_FIELDS)

CONTROLLER_STATE_TOPIC = contract.CONTROLLER_STATE.name   # relative: /<robot>/...
DIAGNOSTICS_TOPIC = contract.DIAGNOSTICS.name
OK, WARN, ERROR = 0, 1, 2   # diagnostic_msgs/DiagnosticStatus levels
DIAGNOSTIC_KEYS = ('e1', 'e2', 'v1_hat', 'v2_hat', 'w1_norm', 'w2_norm', 'alpha_m1',
                   'alpha_m2', 'u_right_commanded', 'u_left_commanded', 'state')


class Mode(Enum):
    """What a follower is doing (the value is key ``state`` of its diagnostics)."""

    WAITING = 'waiting'        # no pose processed yet
    RUNNING = 'running'
    SATURATING = 'saturating'  # a commanded wheel voltage is at the limit
    FAILSAFE = 'failsafe'      # zero voltages: input rejected or missing
    DISARMED = 'disarmed'      # zero voltages: inputs good, not armed (call ~/arm)
    FAULT = 'fault'            # zero voltages: an internal error, latched until ~/arm

    @property
    def level(self):
        """``DiagnosticStatus`` level of this mode."""
        return _LEVELS[self]

    @property
    def reports_values(self):
        """Whether the diagnostics carry the controller's values in this mode."""
        return self in (Mode.RUNNING, Mode.SATURATING)


_LEVELS = {Mode.RUNNING: OK, Mode.WAITING: OK, Mode.SATURATING: WARN, Mode.FAILSAFE: ERROR,
           Mode.DISARMED: OK, Mode.FAULT: ERROR}
STATES = tuple(m.value for m in Mode)   # values of key 'state'

# series key of core.simulation.simulate -> fields of the controller state
SERIES_FIELDS = {
    'e_measured': ('e1', 'e2'),
    'z_dot_hat': ('z_dot_hat1', 'z_dot_hat2'),
    'v_hat': ('v1_hat', 'v2_hat'),
    'w_norm': ('w1_norm', 'w2_norm'),
    'alpha_m': ('alpha_m1', 'alpha_m2'),
    'u_commanded': ('u_r_cmd', 'u_l_cmd'),
}


def status_name(robot):
    """``DiagnosticStatus.name`` of a follower, e.g. ``follower_1/follower_controller``."""
    return f'{robot}/follower_controller'


def pack_state(t, out, failsafe=False):
    """
    Build the controller-state array of one step.

    ``out`` is the :class:`ControlOutput` of one robot's controller (arrays with a
    leading robot axis of length 1, as the follower node calls it).
    """
    row = np.empty(SIZE)
    row[INDEX['t']] = t
    row[1:3] = np.ravel(out.e)[:2]
    row[3:5] = np.ravel(out.z_dot_hat)[:2]
    row[5:7] = np.ravel(out.v_hat)[:2]
    row[7:9] = np.ravel(out.w_norm)[:2]
    row[9:11] = np.ravel(out.alpha_m)[:2]
    row[11:13] = np.ravel(out.u_commanded)[:2]
    row[13:15] = np.ravel(out.u)[:2]
    row[15] = 1.0 if failsafe else 0.0
    return row


def failsafe_state(t):
    """Controller-state array of a step answered with zero voltages (estimates NaN)."""
    row = np.full(SIZE, np.nan)
    row[INDEX['t']] = t
    row[INDEX['u_r']] = row[INDEX['u_l']] = 0.0
    row[INDEX['failsafe']] = 1.0
    return row


def state_at(rows, stamps_ns, tolerance_ns=1000):
    """
    Return the controller's signals of one robot at each step, from its state rows.

    Parameters
    ----------
    rows : array_like, shape (M, SIZE)
        Controller-state arrays (any order); field ``t`` is the answered pose stamp, s.
    stamps_ns : array_like of int, shape (K,)
        Stamps of the steps, ns.
    tolerance_ns : int
        A row within this of a step belongs to it (``t`` is a float in seconds).

    Returns
    -------
    dict
        ``{series key: (K, 2)}`` for the keys of :data:`SERIES_FIELDS`: the newest
        row not after each step; NaN before the first row.

    """
    from ..core.reference import hold_index
    rows = np.asarray(rows, dtype=float).reshape(-1, SIZE)
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    order = np.argsort(rows[:, INDEX['t']], kind='stable')
    rows = rows[order]
    row_ns = np.round(rows[:, INDEX['t']] * 1e9).astype(np.int64)
    idx = hold_index(row_ns, stamps_ns + tolerance_ns)
    held = np.full((len(stamps_ns), SIZE), np.nan)
    ok = idx >= 0
    held[ok] = rows[idx[ok]]
    return {key: held[:, [INDEX[f] for f in fields]] for key, fields in SERIES_FIELDS.items()}


def unpack_state(data):
    """Return the controller-state array as ``{field: value}``; ValueError if malformed."""
    data = np.asarray(data, dtype=float)
    if data.shape != (SIZE,):
        raise ValueError(f'controller_state: expected {SIZE} values, got {data.size}')
    return {name: float(data[i]) for name, i in INDEX.items()}


def level_of(state):
    """Diagnostic level of a ``state`` value (a :class:`Mode` or its string)."""
    return Mode(state).level


def write_state_record(directory, robot, rows):
    """
    Write ``rows`` (controller-state rows, :func:`pack_state`) to ``directory/<robot>.npy``.

    The file is written under a temporary name and renamed, so a reader never sees a
    partial record.  Returns the path.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f'{robot}.npy'
    tmp = directory / f'.{robot}.npy.tmp'
    with open(tmp, 'wb') as stream:
        np.save(stream, np.asarray(rows, dtype=float).reshape(-1, SIZE))
    os.replace(tmp, path)
    return path


def read_state_records(directory, robots):
    """``{robot: (M, SIZE) rows}`` of the records in ``directory`` (missing ones skipped)."""
    out = {}
    for robot in robots:
        path = Path(directory) / f'{robot}.npy'
        if path.exists():
            out[robot] = np.load(path).reshape(-1, SIZE)
    return out


# the follower's safety filter and neighbours (issue #22), after the keys above
SAFETY_KEYS = ('safety', 'safety_margin_m', 'safety_wall_margin_m', 'safety_du_v',
               'safety_min_margin_m', 'safety_filtered_steps', 'safety_braking_steps')
NEIGHBOUR_KEYS = ('neighbours', 'neighbour_poses_rejected', 'neighbour_poses_repeated',
                  'neighbour_poses_out_of_order', 'neighbours_stale')


class SafetyReport:
    """Summarise the safety filter's steps for a follower's /diagnostics (:data:`SAFETY_KEYS`)."""

    def __init__(self):
        self.last = None          # (status, margin, wall margin, |du|) of the newest step
        self.filtered = 0         # steps the filter changed the voltages
        self.braking = 0          # steps it braked (no feasible correction)
        self.min_margin = np.inf  # m, smallest |c_i - c_j| - (D + 2 l) seen

    def add(self, status, margin, wall_margin, du):
        """
        Take one step: ``status`` (``core.safety.STATUS_NAMES``), margins (m), ``|du|`` (V).

        ``inactive``: the law's voltages passed unchanged; ``braking``: no correction
        was feasible.
        """
        self.last = (str(status), float(margin), float(wall_margin), float(du))
        self.filtered += status != 'inactive'
        self.braking += status == 'braking'
        self.min_margin = min(self.min_margin, float(margin))

    def pairs(self, enabled):
        """Return the ``(key, text)`` pairs of the diagnostics."""
        if not enabled:
            return (('safety', 'off'),)
        if self.last is None:
            return (('safety', 'idle'),)
        status, margin, wall, du = self.last
        values = (status, f'{margin:.4g}', f'{wall:.4g}', f'{du:.4g}', f'{self.min_margin:.4g}',
                  str(self.filtered), str(self.braking))
        return tuple(zip(SAFETY_KEYS, values))


def neighbour_pairs(summary, counts):
    """
    Return the :data:`NEIGHBOUR_KEYS` pairs of a follower's neighbours.

    ``summary`` is ``{name: state}`` (``ok``, ``waiting``, ``rejected``, ``stale``),
    ``counts`` the rejected/dropped/stale counters
    (:class:`~wmr_formation_ros.supervision.neighbours.Neighbours`).
    """
    values = (' '.join(f'{name}:{state}' for name, state in summary.items()),
              counts['rejected'], counts['repeated'], counts['out_of_order'], counts['stale'])
    return tuple((key, str(value)) for key, value in zip(NEIGHBOUR_KEYS, values))
