"""
Run results on disk: ``metrics.json``, ``series.npz`` and the Table II summary.

One format for offline runs and ROS runs, so the plotting and metrics tools
read either.
"""

import json
from pathlib import Path

import numpy as np

# Table II of the paper: (rms e1, rms e2, rms u1, rms u2) per scenario.
PAPER_TABLE_II = {
    'comparison': {1: (0.2073, 0.0645, 3.4137, 4.3274), 2: (0.3268, 0.0674, 4.8544, 10.8286),
                   3: (5.6391, 3.2101, 24.8865, 49.2354)},
    'proposed': {1: (0.1945, 0.0403, 1.9691, 2.3261), 2: (0.1888, 0.1945, 4.4967, 8.6882),
                 3: (3.0595, 1.5396, 14.7200, 15.8506)},
}
TABLE_KEYS = ('rms_e1', 'rms_e2', 'rms_u1', 'rms_u2')


def save_run(directory, series, metrics, info=None):
    """Write ``metrics.json`` and ``series.npz`` into ``directory``."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    document = dict(metrics)
    if info:
        document['run'] = info
    (directory / 'metrics.json').write_text(json.dumps(document, indent=2) + '\n')
    names = np.array(info.get('robots', []) if info else [])
    # uncompressed: float series compress by ~9 %, and zlib took 0.6 s of a 2 s simulate
    np.savez(directory / 'series.npz', robots=names, **series)
    return directory


def load_series(directory):
    """Load ``series.npz`` of a result directory as a dict of arrays."""
    with np.load(Path(directory) / 'series.npz', allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def format_summary(metrics, title=''):
    """Table II-style text summary of one run's metrics."""
    lines = [title] if title else []
    header = f"{'follower':<12}" + ''.join(f'{k:>10}' for k in TABLE_KEYS) \
        + f"{'max|u|':>9}{'max|u*|':>10}{'t_s (s)':>9}"
    lines.append(header)
    rows = list(metrics['followers']) + [dict(metrics['mean'], name='mean')]
    for row in rows:
        ts = row['settling_time_s']
        cmd = row['max_abs_u_commanded']
        umax = row['max_abs_u_applied']
        lines.append(f"{row['name']:<12}"
                     + ''.join(f'{row[k]:>10.4f}' if row[k] is not None else f"{'n/a':>10}"
                               for k in TABLE_KEYS)
                     + (f'{umax:>9.2f}' if umax is not None else f"{'n/a':>9}")
                     + (f'{cmd:>10.2f}' if cmd is not None else f"{'n/a':>10}")
                     + (f'{ts:>9.2f}' if ts is not None else f"{'never':>9}"))
    return '\n'.join(lines)
