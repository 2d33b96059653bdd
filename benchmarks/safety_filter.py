"""
The safety filter's cost (issue #22): one robot's control step with 7 neighbours, and the batch.

    .venv/bin/python benchmarks/safety_filter.py [--calls 20000] [--seconds 20] [--json FILE]

1. ``kernel.safety_step`` for one robot with 7 tracked neighbours, called from Python as
   the follower node calls it (the dispatch of the compiled entry point included), on
   ``--calls`` states drawn around a robot whose neighbours stand 0.6-3 m away (about half
   of the calls change the command, the rest leave it alone), after ``control_step``
   made the kernel rows of that state: p50, p99, max in microseconds; the same for
   ``track_neighbour`` x 7 and for ``control_step`` (the law itself) for scale.
2. The batch: ``config/team_8_figure_eight.yaml`` (8 followers) x 16 members for
   ``--seconds`` simulated s: robot-steps per wall second of the uncoupled kernel
   (``run_batch``), of the coupled kernel without the filter (``distances=True``) and with
   ``safety.enabled`` (robot i hears its 7 team-mates), serial and over all cores.

Not part of the test suite; run it under the machine's lock (``flock /tmp/wmr_dds.lock``).
"""

import argparse
import json
import time

from harness import machine
import numpy as np

from wmr_formation_ros.core import batch, kernel as K
from wmr_formation_ros.core.controllers import build_controller
from wmr_formation_ros.core.safety import SafetyOptions
from wmr_formation_ros.core.simulation import Scenario

TEAM = 'team_8_figure_eight'
FILTER = {'safety.enabled': True, 'safety.min_distance': 0.5, 'safety.lookahead': 0.1}


def percentiles(ns):
    """p50, p99 and max of nanosecond samples, in microseconds."""
    us = np.asarray(ns) * 1e-3
    return {'p50_us': float(np.percentile(us, 50)), 'p99_us': float(np.percentile(us, 99)),
            'max_us': float(us.max()), 'calls': int(us.size)}


def step_costs(calls, seed=1):
    """Time ``safety_step`` (1 robot, 7 neighbours), 7 tracker updates and ``control_step``."""
    sc = Scenario.load(1, 'default', overrides=FILTER)
    view = sc.follower_params(sc.robots[0])
    ctrl = build_controller(view, [1.5], [-0.785], 'proposed')
    gains = np.ascontiguousarray(ctrl.table)
    table = np.ascontiguousarray(SafetyOptions.from_params(view).row(ctrl.nominal)[None])
    rng = np.random.default_rng(seed)
    inp = np.zeros((1, K.N_IN))
    out = np.zeros((1, K.N_OUT))
    state = np.zeros((1, K.N_STATE))
    state[:, K.S_ALPHA:K.S_ALPHA + 2] = ctrl.alpha
    flags = np.zeros((1, 2), dtype=np.bool_)
    w = np.ascontiguousarray(rng.normal(scale=0.1, size=(1, 2, ctrl.rbf.size)))
    valid = np.zeros(1, dtype=np.bool_)
    nb = np.zeros((1, 7, 4))
    count = np.full(1, 7, dtype=np.int64)
    info = np.zeros((1, K.N_INFO))
    trk = np.full((7, 4), np.nan)
    form = np.ascontiguousarray(ctrl.form)
    t_safety, t_track, t_control, statuses = [], [], [], []
    clock = time.perf_counter_ns
    for k in range(calls + 200):
        inp[0, 0:3] = rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-np.pi, np.pi)
        inp[0, 3:9] = rng.normal(scale=0.5, size=6)
        inp[0, 9] = 0.02 if k else 0.0
        t0 = clock()
        K.control_step(inp, gains, form, ctrl.rbf.centers, ctrl.inv_width_sq, ctrl.rbf.code,
                       state, flags, w, out, valid)
        t1 = clock()
        ang = rng.uniform(-np.pi, np.pi, 7)
        dist = rng.uniform(0.6, 3.0, 7)
        meas = inp[0, :2] + np.column_stack([np.cos(ang), np.sin(ang)]) * dist[:, None]
        t2 = clock()
        for j in range(7):
            K.track_neighbour(trk, j, meas[j, 0], meas[j, 1], 0.02, 0.5, 0.15)
        t3 = clock()
        nb[0] = trk
        t4 = clock()
        K.safety_step(inp, out, gains, table, nb, count, info, state)
        t5 = clock()
        if k >= 200:   # warm caches and branch predictors first
            t_control.append(t1 - t0)
            t_track.append(t3 - t2)
            t_safety.append(t5 - t4)
            statuses.append(info[0, K.I_STATUS])
    statuses = np.array(statuses)
    return {'safety_step': percentiles(t_safety), 'track_neighbour_x7': percentiles(t_track),
            'control_step': percentiles(t_control),
            'share_filtered': float(np.mean(statuses != K.SAFETY_INACTIVE)),
            'status_counts': {int(s): int(np.sum(statuses == s)) for s in np.unique(statuses)}}


def batch_speed(seconds, members=16, repeat=3):
    """Robot-steps per wall second of the batch: uncoupled, coupled, coupled with the filter."""
    out = {}
    cases = (('uncoupled (run_batch)', {}, False), ('coupled, no filter', {}, True),
             ('coupled, filter on', FILTER, True))
    for parallel in (False, True):
        for label, overrides, distances in cases:
            sc = Scenario.load(TEAM, 'default', overrides=overrides or None)
            team = [batch.Member.from_scenario(sc, 'proposed', seed=m) for m in range(members)]
            batch.run(team, 0.1, parallel=parallel, distances=distances)   # compile / load
            walls = []
            for _ in range(repeat):
                start = time.perf_counter()
                res = batch.run(team, seconds, parallel=parallel, distances=distances)
                walls.append(time.perf_counter() - start)
            robot_steps = res.steps * res.acc.shape[0]
            wall = float(np.median(walls))
            out[f'{label}, {"parallel" if parallel else "serial"}'] = {
                'robots': int(res.acc.shape[0]), 'steps': int(res.steps), 'wall_s': wall,
                'robot_steps_per_s': robot_steps / wall}
    return out


def main(argv=None):
    """Run both parts and print markdown tables."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--calls', type=int, default=20000)
    parser.add_argument('--seconds', type=float, default=20.0)
    parser.add_argument('--json')
    args = parser.parse_args(argv)
    facts = machine()
    steps = step_costs(args.calls)
    print(f"kernel back-end {K.BACKEND}; {facts['cpu']}, load {' '.join(facts['loadavg'])}")
    print('\n| call (1 robot, 7 neighbours) | p50 us | p99 us | max us |\n|---|---|---|---|')
    for key in ('safety_step', 'track_neighbour_x7', 'control_step'):
        p = steps[key]
        print(f"| `{key}` | {p['p50_us']:.2f} | {p['p99_us']:.2f} | {p['max_us']:.1f} |")
    print(f"\nfilter changed the command in {100 * steps['share_filtered']:.0f} % of "
          f"{steps['safety_step']['calls']} calls ({steps['status_counts']})")
    speed = batch_speed(args.seconds)
    print('\n| batch (16 x 8 robots) | robots | wall s | robot-steps/s |\n|---|---|---|---|')
    for label, row in speed.items():
        print(f"| {label} | {row['robots']} | {row['wall_s']:.2f} | "
              f"{row['robot_steps_per_s']:.3g} |")
    if args.json:
        with open(args.json, 'w') as stream:
            json.dump({'machine': facts, 'backend': K.BACKEND, 'step': steps, 'batch': speed},
                      stream, indent=1)


if __name__ == '__main__':
    main()
