"""
Run records of the plant simulator (``record_path``) and their metrics.

The simulator saves one ``.npz`` with, per control step ``k``: ``t`` (s since the
start), ``stamp_ns``, true ``pose`` (K, N, 3) and body velocity ``v`` before the
step, the published ``pose_measured`` and the applied voltages ``u`` (K, N, 2)
held over the step; plus every leader reference it received
(``reference_stamp_ns``, ``reference_p``/``_p_dot``/``_p_ddot``, and the leader's own
time of each, ``reference_leader_ns``, from its ``time_from_start``) and ``robots``.
:func:`read_record` turns it into the series of
:func:`wmr_formation_ros.core.simulation.simulate` (what a record cannot know,
such as the controllers' internal estimates, is NaN) so that
:func:`wmr_formation_ros.core.metrics.compute_metrics` runs on it.
"""

import numpy as np

from .diagnostics import SERIES_FIELDS
from ..core.metrics import compute_metrics
from ..core.reference import held_references, hold_index
from ..core.series import derive, unknown


class Recorder:
    """Collects the simulator's rows and received references; saves an ``.npz``."""

    def __init__(self, robots, mode):
        self.robots = list(robots)
        self.mode = mode
        self.rows = []
        self.references = {}
        self.leader_ns = {}

    def add_reference(self, stamp_ns, ref, leader_ns=None):
        """Remember a received leader reference (``leader_ns``: its leader time, ns)."""
        self.references[int(stamp_ns)] = ref
        if leader_ns is not None:
            self.leader_ns[int(stamp_ns)] = int(leader_ns)

    def add(self, t, stamp_ns, pose, v, measured, u):
        """Append one control step."""
        self.rows.append((t, int(stamp_ns), np.array(pose), np.array(v), np.array(measured),
                          np.array(u)))

    def save(self, path):
        """Write the record to ``path`` (``.npz``)."""
        n = len(self.robots)
        rows = self.rows
        stamps = sorted(self.references)
        refs = [self.references[s] for s in stamps]
        np.savez(
            path, robots=np.array(self.robots), mode=np.array(self.mode),
            t=np.array([r[0] for r in rows], dtype=float),
            stamp_ns=np.array([r[1] for r in rows], dtype=np.int64),
            pose=np.array([r[2] for r in rows]).reshape(-1, n, 3),
            v=np.array([r[3] for r in rows]).reshape(-1, n, 2),
            pose_measured=np.array([r[4] for r in rows]).reshape(-1, n, 3),
            u=np.array([r[5] for r in rows]).reshape(-1, n, 2),
            reference_stamp_ns=np.array(stamps, dtype=np.int64),
            reference_p=np.array([r.p for r in refs]).reshape(-1, 3),
            reference_p_dot=np.array([r.p_dot for r in refs]).reshape(-1, 3),
            reference_p_ddot=np.array([r.p_ddot for r in refs]).reshape(-1, 3),
            reference_leader_ns=np.array([self.leader_ns.get(s, -1) for s in stamps],
                                         dtype=np.int64))


def leader_times(record, stamps_ns):
    """
    Return the leader's own time (s) at each stamp, or None if the record lacks it.

    The newest reference not after each stamp gives its leader time plus the stamp's
    lead over it (NaN before the first reference); a record without
    ``reference_leader_ns`` (older, or a leader that sent none) gives None.
    """
    leader = record.get('reference_leader_ns')
    if leader is None or not len(leader) or np.any(leader < 0):
        return None
    ref_ns = np.asarray(record['reference_stamp_ns'], dtype=np.int64)
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    idx = hold_index(ref_ns, stamps_ns)
    out = np.full(len(stamps_ns), np.nan)
    ok = idx >= 0
    out[ok] = (leader[idx[ok]] + (stamps_ns[ok] - ref_ns[idx[ok]])) / 1e9
    return out


def leader_at(record, stamps_ns):
    """Leader reference at each stamp: the newest received not after it, extrapolated."""
    return held_references(record['reference_stamp_ns'], record['reference_p'],
                           record['reference_p_dot'], record['reference_p_ddot'], stamps_ns)


def read_record(path, rho, theta):
    """
    Series of a record (:mod:`wmr_formation_ros.core.series`) for the formation vectors.

    Parameters
    ----------
    path : path
        The simulator's ``.npz`` record.
    rho, theta : array_like, shape (N,)
        Formation vectors of the recorded robots, m and rad.

    Returns
    -------
    dict
        The series; the controllers' own signals are NaN; ``robots`` holds the names.

    """
    with np.load(path) as data:
        record = {k: data[k] for k in data.files}
    rho, theta = np.asarray(rho, dtype=float), np.asarray(theta, dtype=float)
    pose, v = record['pose'], record['v']
    leader, leader_dot, leader_ddot = leader_at(record, record['stamp_ns'])
    series = {'t': record['t'], 'stamp_ns': record['stamp_ns'], 'pose': pose,
              'pose_measured': record['pose_measured'], 'v': v, 'u': record['u'],
              'leader': leader, 'leader_dot': leader_dot, 'leader_ddot': leader_ddot}
    series.update(derive(pose, v, leader, rho, theta))
    # the controllers' signals a controller_state row carries (no error_signal: the column
    # is absent rather than all NaN, issue #20); filled from the states by the bringup
    series.update(unknown(*record['u'].shape[:2], keys=tuple(SERIES_FIELDS)))
    series['robots'] = [str(r) for r in record['robots']]
    return series


def record_metrics(path, rho, theta):
    """:func:`compute_metrics` of a record (unknown internal signals give None)."""
    series = read_record(path, rho, theta)
    return compute_metrics(series, series['robots'])
