"""
Fig. 5-style figures of a run (matplotlib, imported only by the offline tools).

``plot_run`` draws (a) x-y paths, (b) tracking errors, (c) voltages, (d) velocity
estimation errors, (e) weight norms and (f) alpha_M estimates from a series
dict, whether it came from the offline simulator or a ROS recording.
"""

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _xy_panel(ax, series, robots, title):
    ax.plot(series['leader'][:, 0], series['leader'][:, 1], 'k--', lw=1.5, label='leader')
    for i, name in enumerate(robots):
        ax.plot(series['pose'][:, i, 0], series['pose'][:, i, 1], lw=1, label=name)
        ax.plot(series['pose'][0, i, 0], series['pose'][0, i, 1], 'o', ms=4, color='gray')
    ax.set(title=title, xlabel='x (m)', ylabel='y (m)')
    ax.axis('equal')
    ax.legend(fontsize=7)


def _time_panel(ax, t, data, robots, title, clip=None):
    for i, name in enumerate(robots):
        ax.plot(t, data[:, i, 0], lw=0.8, label=f'{name} [1]')
        ax.plot(t, data[:, i, 1], lw=0.8, ls='--', label=f'{name} [2]')
    ax.set(title=title, xlabel='t (s)')
    ax.grid(alpha=0.3)
    finite = np.abs(data[np.isfinite(data)])
    if clip is not None and finite.size:
        ax.set_ylim(-min(clip, finite.max()), min(clip, finite.max()))


def save_figure(fig, path, title):
    """Title, lay out, write (PNG, 90 dpi) and close a figure; returns the path."""
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_run(series, robots, path, title=''):
    """Write the six-panel figure to ``path`` (PNG); returns the path."""
    t = series['t']
    fig, axes = plt.subplots(3, 2, figsize=(12, 12))
    _xy_panel(axes[0, 0], series, robots, '(a) x-y paths')
    panels = [
        (axes[0, 1], series['e'], '(b) tracking errors $e_{1,i}, e_{2,i}$ (m)', None),
        (axes[1, 0], series['u'], '(c) applied voltages $u_{a,i}$ (V)', None),
        (axes[1, 1], series['z_dot_hat'] - series['z_dot'],
         '(d) velocity estimation errors (m/s)', 5.0),
        (axes[2, 0], series['w_norm'], r'(e) weight norms $\|\hat w_{1,i}\|, \|\hat w_{2,i}\|$',
         None),
        (axes[2, 1], series['alpha_m'], r'(f) $\hat\alpha_{M,i}$', None),
    ]
    for ax, data, label, clip in panels:
        _time_panel(ax, t, data, robots, label, clip)
    axes[0, 1].legend(fontsize=6, ncol=2)
    return save_figure(fig, path, title)


def plot_overview(series, robots, path, title=''):
    """Figs. 6-8-style figure: x-y paths, tracking errors and voltages; returns the path."""
    fig, axes = plt.subplots(1, 3, figsize=(16, 5))
    _xy_panel(axes[0], series, robots, 'x-y paths')
    _time_panel(axes[1], series['t'], series['e'], robots, 'formation errors (m)')
    _time_panel(axes[2], series['t'], series['u'], robots, 'wheel voltages (V)')
    axes[1].legend(fontsize=6, ncol=2)
    return save_figure(fig, path, title)


def plot_min_distance(runs, path, min_distance=None, title=''):
    """
    Minimum pairwise distance of a team over time, one line per run (issue #22's figure).

    Parameters
    ----------
    runs : dict
        label -> series dict with ``t`` (K,) and ``pose`` (K, N, 3) (true poses);
        e.g. ``{'with the filter': ..., 'without the filter': ...}``.
    path : path
        PNG to write.
    min_distance : float, optional
        m, ``safety.min_distance``: drawn as a horizontal line.
    title : str
        Figure title.

    Returns
    -------
    pathlib.Path

    """
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5))
    ax = axes[0]
    for label, series in runs.items():
        ax.plot(series['t'], pair_distance(series['pose']), lw=1.2, label=label)
    if min_distance is not None:
        ax.axhline(min_distance, color='r', ls=':', lw=1.2,
                   label=f'safety.min_distance {min_distance:g} m')
    ax.set(title='minimum distance between two robots', xlabel='t (s)', ylabel='m')
    ax.set_ylim(bottom=0.0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax = axes[1]
    for label, series in runs.items():
        e = np.linalg.norm(series['e'], axis=2).max(axis=1) if 'e' in series else None
        if e is not None:
            ax.semilogy(series['t'], np.maximum(e, 1e-4), lw=1.0, label=label)
    ax.axhline(0.02, color='gray', ls=':', lw=1.0, label='2 cm')
    ax.set(title='largest formation error $\\|e_i\\|$ (m)', xlabel='t (s)')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path, title)


def pair_distance(pose):
    """Smallest distance between two robots at every sample: ``pose`` (K, N, 3) -> (K,)."""
    p = np.asarray(pose)[:, :, None, :2] - np.asarray(pose)[:, None, :, :2]
    d = np.linalg.norm(p, axis=3)
    n = d.shape[1]
    d[:, np.arange(n), np.arange(n)] = np.inf
    return d.min(axis=(1, 2))
