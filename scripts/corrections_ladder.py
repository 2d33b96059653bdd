"""
Evidence for config/corrections.yaml: apply the corrections one at a time.

Starts from the paper's printed values (config/paper.yaml + scenario_1.yaml) and
adds each documented correction cumulatively, printing the full-length Scenario 1
metrics of both controllers as markdown rows.  Run from the repository root:

    .venv/bin/python scripts/corrections_ladder.py [SCENARIO]
"""

from concurrent.futures import ProcessPoolExecutor
import sys

from wmr_formation_ros.core.simulation import Scenario, simulate

STEPS = [
    ('paper as printed', {}),
    ('+ K_tau = 0.2639 N m/A', {'robot.K_tau': 0.2639}),
    ('+ force_map derived', {'plant.force_map': 'derived'}),
    ('+ plant RK4 at 1 ms', {'plant.integrator': 'rk4', 'plant.dt': 0.001}),
    ('+ observer exact, init on z(0)', {'observer.discretization': 'exact',
                                        'observer.initialization': 'first_measurement'}),
    ('+ Omega = 1.1 I (condition 55)', {'proposed.omega': [1.1, 1.1],
                                        'comparison.omega': [1.1, 1.1]}),
    ('+ comparison generalized map, nn_sign -1', {'comparison.input_map': 'generalized',
                                                  'comparison.nn_sign': -1.0}),
]


def _job(job):
    index, scenario, controller = job
    overrides = {}
    for _, step in STEPS[:index + 1]:
        overrides.update(step)
    return job, simulate(Scenario.load(scenario, 'paper', overrides=overrides),
                         controller).metrics['mean']


def _fmt(value):
    return 'n/a' if value is None else f'{value:.3f}'


def main():
    """Print the ladder as markdown rows."""
    scenario = int(sys.argv[1]) if len(sys.argv) > 1 else 1
    jobs = [(i, scenario, c) for i in range(len(STEPS)) for c in ('proposed', 'comparison')]
    print('| configuration | controller | rms e1 | rms e2 | rms u1 | rms u2 | max abs u* '
          '| settling (s) | final alpha_M1 |')
    print('|---|---|---|---|---|---|---|---|---|')
    with ProcessPoolExecutor(2) as pool:
        for (i, _, c), m in pool.map(_job, jobs):
            keys = ('rms_e1', 'rms_e2', 'rms_u1', 'rms_u2', 'max_abs_u_commanded',
                    'settling_time_s', 'final_alpha_m1')
            print(f'| {STEPS[i][0]} | {c} | ' + ' | '.join(_fmt(m[k]) for k in keys) + ' |',
                  flush=True)


if __name__ == '__main__':
    main()
