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


def plot_run(series, robots, path, title=''):
    """Write the six-panel figure to ``path`` (PNG); returns the path."""
    t = series['t']
    fig, axes = plt.subplots(3, 2, figsize=(12, 12))
    ax = axes[0, 0]
    ax.plot(series['leader'][:, 0], series['leader'][:, 1], 'k--', lw=1.5, label='leader')
    for i, name in enumerate(robots):
        ax.plot(series['pose'][:, i, 0], series['pose'][:, i, 1], lw=1, label=name)
        ax.plot(series['pose'][0, i, 0], series['pose'][0, i, 1], 'o', ms=4, color='gray')
    ax.set(title='(a) x-y paths', xlabel='x (m)', ylabel='y (m)')
    ax.axis('equal')
    ax.legend(fontsize=7)
    panels = [
        (axes[0, 1], 'e', '(b) tracking errors $e_{1,i}, e_{2,i}$ (m)'),
        (axes[1, 0], 'u', '(c) applied voltages $u_{a,i}$ (V)'),
        (axes[1, 1], None, '(d) velocity estimation errors (m/s)'),
        (axes[2, 0], 'w_norm', r'(e) weight norms $\|\hat w_{1,i}\|, \|\hat w_{2,i}\|$'),
        (axes[2, 1], 'alpha_m', r'(f) $\hat\alpha_{M,i}$'),
    ]
    for ax, key, label in panels:
        data = series['z_dot_hat'] - series['z_dot'] if key is None else series[key]
        for i, name in enumerate(robots):
            ax.plot(t, data[:, i, 0], lw=0.8, label=f'{name} [1]')
            ax.plot(t, data[:, i, 1], lw=0.8, ls='--', label=f'{name} [2]')
        ax.set(title=label, xlabel='t (s)')
        ax.grid(alpha=0.3)
        if key is None:
            finite = np.abs(data[np.isfinite(data)])
            if finite.size:
                ax.set_ylim(-min(5.0, finite.max()), min(5.0, finite.max()))
    axes[0, 1].legend(fontsize=6, ncol=2)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_overview(series, robots, path, title=''):
    """Figs. 6-8-style figure: x-y paths, tracking errors and voltages; returns the path."""
    t = series['t']
    fig, axes = plt.subplots(1, 3, figsize=(16, 5))
    ax = axes[0]
    ax.plot(series['leader'][:, 0], series['leader'][:, 1], 'k--', lw=1.5, label='leader')
    for i, name in enumerate(robots):
        ax.plot(series['pose'][:, i, 0], series['pose'][:, i, 1], lw=1, label=name)
    ax.set(title='x-y paths', xlabel='x (m)', ylabel='y (m)')
    ax.axis('equal')
    ax.legend(fontsize=7)
    for ax, key, label in ((axes[1], 'e', 'formation errors (m)'),
                           (axes[2], 'u', 'wheel voltages (V)')):
        for i, name in enumerate(robots):
            ax.plot(t, series[key][:, i, 0], lw=0.8, label=f'{name} [1]')
            ax.plot(t, series[key][:, i, 1], lw=0.8, ls='--', label=f'{name} [2]')
        ax.set(title=label, xlabel='t (s)')
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=6, ncol=2)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
