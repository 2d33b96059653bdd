"""
Issue targets of the shipped configurations, measured (docs/paper_notes.md item 15).

For every variant, network input and law: per scenario the largest ``||e||`` of any
follower after the transient (5 s; 40 s in Scenario 3), the largest rms ``||e||`` over
the last 20 s, the largest commanded ``|u|`` after 1 s and the largest applied ``|u|``.
Usage: ``python scripts/targets.py [--variant default] [--input paper|body_velocity]``.
"""

import argparse

import numpy as np

from wmr_formation_ros.core import batch
from wmr_formation_ros.core.simulation import Scenario

TRANSIENT = {1: 5.0, 2: 5.0, 3: 40.0}


def measure(variant, kind, rbf_input=None):
    """Return ``{scenario: (max_e_window, rms_e_last, max_u_cmd_late, max_u)}``."""
    overrides = {'rbf.input': rbf_input} if rbf_input else None
    members = [batch.Member.from_scenario(Scenario.load(s, variant, overrides=overrides), kind,
                                          tag=s) for s in (1, 2, 3)]
    res = batch.run(members, 125.66, windows=[(TRANSIENT[s], 1.0, 20.0) for s in (1, 2, 3)])
    met = res.robot_metrics()
    out = {}
    for m, s in enumerate((1, 2, 3)):
        sl = res.robots(m)
        out[s] = (float(np.max(met['max_e_window'][sl])), float(np.max(met['rms_e_last'][sl])),
                  float(np.max(met['max_abs_u_commanded_late'][sl])),
                  float(np.max(met['max_abs_u_applied'][sl])), float(np.mean(met['rms_e1'][sl])))
    return out


def main():
    """Print the markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--variant', action='append')
    parser.add_argument('--input', action='append', choices=('paper', 'body_velocity'))
    args = parser.parse_args()
    print('| variant | input | law | scenario | max ||e|| after transient (m) | '
          'rms ||e|| last 20 s (m) | max commanded |u| after 1 s (V) | max applied |u| (V) '
          '| mean rms e1 (m) |')
    print('|---|---|---|---|---|---|---|---|---|')
    for variant in args.variant or ['corrected', 'default']:
        for rbf_input in args.input or [None]:
            for kind in ('proposed', 'comparison'):
                for s, (a, b, c, d, e) in measure(variant, kind, rbf_input).items():
                    print(f'| {variant} | {rbf_input or "(file)"} | {kind} | {s} | {a:.4f} | '
                          f'{b:.4f} | {c:.1f} | {d:.1f} | {e:.4f} |')


if __name__ == '__main__':
    main()
