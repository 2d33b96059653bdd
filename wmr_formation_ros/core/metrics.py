"""
Performance indices of Section 4.2, eqs. (62)-(63), and the other run metrics.

Time series are sampled at the control period; the integral of (62)-(63) is taken
as the mean over samples ``k = 0 .. K-1`` (rectangle rule over ``[0, T_f)``).
Beside the paper's indices: the closest approach of each robot to any other
(``min_distance_m``, :func:`min_distances`) and the share of control periods in which a
wheel saturated (``saturated_share``, :func:`saturated`); ``team`` holds the team's
closest approach and the share of periods in which any robot saturated.

The metrics cover the *valid window* (:func:`valid_window`): from the first sample
at which the true formation error of every follower is known -- the leader
reference has arrived -- to the end.  An offline or lockstep run is valid from
``t = 0``; a real-time run over ROS only from the leader's first reference.  The
metrics of the controller's own signals (commanded voltages, velocity estimate,
weights, ``alpha_M``) cover the samples of the window in which the law ran (not
NaN: a follower answering with zero voltages has no estimates); their count is
``window['controller_samples']``.  The window is reported in ``metrics['window']``.
"""

import math

import numpy as np

SETTLING_THRESHOLD = 0.1  # m, on the formation error norm ||e_i||

METRIC_KEYS = ('rms_e1', 'rms_e2', 'rms_u1', 'rms_u2', 'max_abs_u_applied',
               'max_abs_u_commanded', 'settling_time_s', 'rms_velocity_estimation_error',
               'max_w1_norm', 'max_w2_norm', 'final_alpha_m1', 'final_alpha_m2',
               'min_distance_m', 'saturated_share')


def rms(x, axis=0):
    """Eqs. (62)-(63): ``sqrt(1/T_f int |x|^2 dt)`` for uniformly sampled ``x``."""
    return np.sqrt(np.mean(np.square(x), axis=axis))


def settling_time(t, error_norm, threshold=SETTLING_THRESHOLD):
    """Time after which ``error_norm`` stays below ``threshold`` to the end; None if never."""
    above = np.nonzero(error_norm >= threshold)[0]
    if above.size == 0:
        return float(t[0])
    last = above[-1]
    if last == len(t) - 1:
        return None
    return float(t[last + 1])


def min_distances(pose):
    """
    Closest approach of every robot to any other one over the run.

    Parameters
    ----------
    pose : ndarray, shape (K, N, 3)
        Poses ``(x, y, phi)`` of the axle midpoints; non-finite samples are skipped.

    Returns
    -------
    ndarray, shape (N,)
        m, ``min_k min_{j != i} ||(x, y)_i - (x, y)_j||``; NaN for a lone robot.

    """
    xy = np.asarray(pose, dtype=float)[..., :2]
    n = xy.shape[1]
    if n < 2:
        return np.full(n, np.nan)
    gap = np.linalg.norm(xy[:, :, None, :] - xy[:, None, :, :], axis=-1)   # (K, N, N)
    gap[:, np.arange(n), np.arange(n)] = np.inf
    gap[~np.isfinite(gap)] = np.inf
    out = gap.min(axis=(0, 2))
    return np.where(np.isfinite(out), out, np.nan)


def saturated(u_applied, u_commanded):
    """
    Periods in which a wheel's applied voltage differs from the commanded one.

    Parameters
    ----------
    u_applied, u_commanded : ndarray, shape (K, N, 2)
        V.  Samples with a non-finite command are unknown (NaN in the result).

    Returns
    -------
    ndarray, shape (K, N)
        1.0 where either wheel was saturated (``|u* - u| > 1e-9 (1 + |u|)``), 0.0 where
        not, NaN where unknown.

    """
    known = np.all(np.isfinite(u_commanded), axis=-1) & np.all(np.isfinite(u_applied), axis=-1)
    with np.errstate(invalid='ignore'):
        clipped = np.any(np.abs(u_commanded - u_applied) > 1e-9 * (1.0 + np.abs(u_applied)),
                         axis=-1)
    return np.where(known, clipped.astype(float), np.nan)


def _share(flags):
    known = flags[np.isfinite(flags)]
    return float(np.mean(known)) if known.size else None


def _clean(x):
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


WINDOW_RULE = ('from the first sample with a known leader reference (true formation error '
               'finite for every follower) to the end; controller signals where the law ran')


def _ran(x):
    """Return the samples of ``x`` (K, ...) in which the law ran (rows without NaN)."""
    x = np.asarray(x, dtype=float)
    rows = ~np.isnan(x.reshape(len(x), -1)).any(axis=1)
    return x[rows]


def _last(x):
    ran = _ran(x)
    return ran[-1] if len(ran) else np.nan


def _max(x):
    ran = _ran(x)
    return np.max(ran) if ran.size else np.nan


def valid_window(series):
    """
    Return the index of the first sample of the valid window (K if none).

    Parameters
    ----------
    series : dict
        A run's series (:mod:`wmr_formation_ros.core.series`); reads ``e`` (K, N, 2).

    Returns
    -------
    int

    """
    known = np.isfinite(series['e']).all(axis=(1, 2))
    first = np.flatnonzero(known)
    return int(first[0]) if first.size else len(known)


def compute_metrics(series, names):
    """
    Metrics per follower and their mean over the valid window of a run's series.

    Parameters
    ----------
    series : dict
        ``t`` (K,) s and (K, N, 2) ``e``, ``u``, ``u_commanded``, ``z_dot_hat``,
        ``z_dot``, ``w_norm``, ``alpha_m`` (:mod:`wmr_formation_ros.core.series`).
    names : list of str
        The N follower names.

    Returns
    -------
    dict
        ``followers`` (one dict of :data:`METRIC_KEYS` each, None where not finite),
        ``mean``, ``duration_s`` and ``samples`` of the whole series, ``window``
        (``start_s``, ``end_s``, ``samples``, ``rule``) of the metrics.

    """
    t_all = series['t']
    step = float(t_all[1] - t_all[0]) if len(t_all) > 1 else 0.0
    k0 = valid_window(series)
    window = {'start_s': float(t_all[k0]) if k0 < len(t_all) else None,
              'end_s': float(t_all[-1] + step), 'samples': int(len(t_all) - k0),
              'rule': WINDOW_RULE}
    if k0 >= len(t_all):
        followers = [dict(dict.fromkeys(METRIC_KEYS), name=name) for name in names]
        return {'followers': followers, 'mean': dict.fromkeys(METRIC_KEYS),
                'team': {'min_distance_m': None, 'saturated_share': None},
                'duration_s': float(t_all[-1] - t_all[0] + step),
                'samples': int(len(t_all)), 'window': window}
    series = {k: series[k][k0:] for k in ('t', 'e', 'u', 'u_commanded', 'z_dot_hat', 'z_dot',
                                          'w_norm', 'alpha_m', 'pose') if k in series}
    t = series['t']
    e = series['e']                    # (K, N, 2) true formation error
    u = series['u']                    # (K, N, 2) applied
    u_cmd = series['u_commanded']
    vel_err = series['z_dot_hat'] - series['z_dot']
    distance = min_distances(series['pose']) if 'pose' in series else np.full(len(names), np.nan)
    sat = saturated(u, u_cmd)
    window['controller_samples'] = [int(len(_ran(u_cmd[:, i]))) for i in range(len(names))]
    followers = []
    for i, name in enumerate(names):
        m = {
            'name': name,
            'rms_e1': rms(e[:, i, 0]),
            'rms_e2': rms(e[:, i, 1]),
            'rms_u1': rms(u[:, i, 0]),
            'rms_u2': rms(u[:, i, 1]),
            'max_abs_u_applied': np.max(np.abs(u[:, i])),
            'max_abs_u_commanded': _max(np.abs(u_cmd[:, i])),
            'settling_time_s': settling_time(t, np.linalg.norm(e[:, i], axis=1)),
            'rms_velocity_estimation_error': rms(_ran(np.linalg.norm(vel_err[:, i], axis=1)))
            if _ran(vel_err[:, i]).size else np.nan,
            'max_w1_norm': _max(series['w_norm'][:, i, 0]),
            'max_w2_norm': _max(series['w_norm'][:, i, 1]),
            'final_alpha_m1': _last(series['alpha_m'][:, i, 0]),
            'final_alpha_m2': _last(series['alpha_m'][:, i, 1]),
            'min_distance_m': distance[i],
            'saturated_share': _share(sat[:, i]),
        }
        followers.append({k: (v if k == 'name' else _clean(v)) for k, v in m.items()})
    mean = {}
    for key in METRIC_KEYS:
        values = [f[key] for f in followers]
        mean[key] = None if any(v is None for v in values) else float(np.mean(values))
    team_sat = np.where(np.all(np.isfinite(sat), axis=1), np.any(sat > 0.0, axis=1), np.nan)
    team = {'min_distance_m': _clean(np.nanmin(distance)) if np.any(np.isfinite(distance))
            else None,
            'saturated_share': _share(team_sat)}   # a period with any robot saturated
    return {'followers': followers, 'mean': mean, 'team': team,
            'duration_s': float(t_all[-1] - t_all[0] + step),
            'samples': int(len(t_all)), 'window': window}
