"""
The time series of a run: one schema for the offline loop, the simulator's record and bags.

A series is a dict of arrays with time as the leading axis (K samples at the
control period) and N followers:

* ``t`` (K,) s since the start; ``stamp_ns`` (K,) when the run has stamps;
* ``pose``, ``pose_measured`` (K, N, 3): true and measured ``(x, y, phi)``;
* ``leader``, ``leader_dot``, ``leader_ddot`` (K, 3): the leader reference used;
* (K, N, 2): ``u`` applied and ``u_commanded`` voltages (V); ``v`` true body
  velocity; the controller's own signals :data:`CONTROLLER_KEYS` (``e_measured``,
  ``z_dot_hat``, ``v_hat``, ``w_norm``, ``alpha_m``, ``error_signal``); and the
  signals :func:`derive` computes from the true state: ``z`` (9), the true error
  ``e = z - z_d`` and ``z_dot = J v`` (10).

What a source cannot know is NaN (:func:`unknown`).
"""

import numpy as np

from .formation import jacobian, output

CONTROLLER_KEYS = ('u_commanded', 'e_measured', 'z_dot_hat', 'v_hat', 'w_norm', 'alpha_m',
                   'error_signal')
DERIVED_KEYS = ('z', 'e', 'z_dot')
PAIR_KEYS = ('u', 'e', 'z', 'z_dot', 'v') + CONTROLLER_KEYS   # (K, N, 2) each


def derive(pose, v, leader, rho, theta):
    """
    Compute the true formation output, error and output rate of every sample.

    Parameters
    ----------
    pose : ndarray, shape (K, N, 3)
        True poses ``(x m, y m, phi rad)``.
    v : ndarray, shape (K, N, 2)
        True body velocities (m/s, rad/s).
    leader : ndarray, shape (K, 3)
        Leader pose; its ``(x, y)`` is the desired output ``z_d``.
    rho, theta : ndarray, shape (N,)
        Formation vectors, m and rad.

    Returns
    -------
    dict
        ``z`` (9), ``e = z - z_d`` and ``z_dot = J(p) v`` (10), each (K, N, 2).

    """
    z = output(pose, rho, theta)
    return {'z': z, 'e': z - leader[:, None, :2],
            'z_dot': np.einsum('...ij,...j->...i', jacobian(pose, rho, theta), v)}


def unknown(steps, n, keys=CONTROLLER_KEYS):
    """Return NaN arrays (K, N, 2) for the signals a source does not hold."""
    return {key: np.full((steps, n, 2), np.nan) for key in keys}
