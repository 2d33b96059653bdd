"""
Run records of the plant simulator (``record_path``) and their metrics.

The simulator saves one ``.npz`` with, per control step ``k``: ``t`` (s since the
start), ``stamp_ns``, true ``pose`` (K, N, 3) and body velocity ``v`` before the
step, the published ``pose_measured`` and the applied voltages ``u`` (K, N, 2)
held over the step; plus every leader reference it received
(``reference_stamp_ns``, ``reference_p``/``_p_dot``/``_p_ddot``) and ``robots``.
:func:`load_series` turns it into the series of
:func:`wmr_formation_ros.core.simulation.simulate` (what a record cannot know,
such as the controllers' internal estimates, is NaN) so that
:func:`wmr_formation_ros.core.metrics.compute_metrics` runs on it.
"""

import numpy as np

from ..core.formation import jacobian, output
from ..core.leader import Reference
from ..core.metrics import compute_metrics
from ..core.timing import to_s

UNKNOWN = ('u_commanded', 'e_measured', 'z_dot_hat', 'v_hat', 'w_norm', 'alpha_m',
           'error_signal')


class Recorder:
    """Collects the simulator's rows and received references; saves an ``.npz``."""

    def __init__(self, robots, mode):
        self.robots = list(robots)
        self.mode = mode
        self.rows = []
        self.references = {}

    def add_reference(self, stamp_ns, ref):
        """Remember a received leader reference."""
        self.references[int(stamp_ns)] = ref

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
            reference_p_ddot=np.array([r.p_ddot for r in refs]).reshape(-1, 3))


def leader_at(record, stamps_ns):
    """Leader reference at each stamp: the newest received not after it, extrapolated."""
    ref_stamps = record['reference_stamp_ns']
    out = np.full((3, len(stamps_ns), 3), np.nan)
    for k, stamp in enumerate(stamps_ns):
        i = int(np.searchsorted(ref_stamps, stamp, side='right')) - 1
        if i < 0:
            continue
        ref = Reference(to_s(int(ref_stamps[i])), record['reference_p'][i],
                        record['reference_p_dot'][i], record['reference_p_ddot'][i])
        if int(ref_stamps[i]) != int(stamp):
            ref = ref.extrapolate(to_s(int(stamp)))
        out[0, k], out[1, k], out[2, k] = ref.p, ref.p_dot, ref.p_ddot
    return out


def load_series(path, rho, theta):
    """Series dict of a record (keys as ``simulate()``), for formation ``rho``, ``theta``."""
    with np.load(path) as data:
        record = {k: data[k] for k in data.files}
    rho, theta = np.asarray(rho, dtype=float), np.asarray(theta, dtype=float)
    pose, v = record['pose'], record['v']
    leader, leader_dot, leader_ddot = leader_at(record, record['stamp_ns'])
    z = output(pose, rho, theta)
    series = {'t': record['t'], 'pose': pose, 'pose_measured': record['pose_measured'],
              'v': v, 'u': record['u'], 'leader': leader, 'leader_dot': leader_dot,
              'leader_ddot': leader_ddot, 'z': z, 'e': z - leader[:, None, :2],
              'z_dot': np.einsum('knij,knj->kni', jacobian(pose, rho, theta), v)}
    for key in UNKNOWN:
        series[key] = np.full(record['u'].shape, np.nan)
    series['robots'] = [str(r) for r in record['robots']]
    return series


def record_metrics(path, rho, theta):
    """:func:`compute_metrics` of a record (unknown internal signals give None)."""
    series = load_series(path, rho, theta)
    return compute_metrics(series, series['robots'])
