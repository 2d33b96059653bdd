"""
Lockstep step cost by team size, and the whole ``run 1 --lockstep`` split into its phases.

    .venv/bin/python benchmarks/lockstep_cost.py [--followers 4,8,32] [--duration 10] \
        [--repeat 3] [--per-process K] [--whole 1] [--json FILE]

Part 1 (issue #21 item 4): the figure-eight grid team of
``config/team_32_figure_eight.yaml`` with N followers
(:func:`wmr_formation_ros.bringup.team.write_figure_eight_team`), its nodes started
directly in lockstep (no bringup monitor) in the bringup's default layout
(:func:`~wmr_formation_ros.bringup.team.default_followers_per_process`: one process per
follower up to 8, balanced ``follower_team`` groups of at most 8 above) or
``--per-process K``; per run the simulator's ``lockstep speed`` line (wall time from step
0 to the last step) and the CPU seconds of every process over the stepping.

Part 2: ``--whole R`` runs the whole ``wmr-formation run 1 --lockstep --no-progress``
(Scenario 1, 125.66 s simulated) R times and splits its wall time with the nodes' log
stamps (ROS log lines carry the wall clock): **start-up** (command start to the
simulator's ``starting lockstep``), **stepping** (its ``lockstep speed`` line),
**stop** (end of stepping to the last node's exit line) and **results** (the rest:
metrics, ``series.npz``, the two figures).

Run it under ``flock /tmp/wmr_dds.lock`` (the machine's 2 cores are shared).
"""

import argparse
import json
import os
from pathlib import Path
import re
import subprocess
import sys
import tempfile
import time

from harness import (LOCKSTEP_SPEED as SPEED, machine, median_of, Team, team_cpu as _cpu,
                     write_report)
from wmr_formation_ros.bringup.team import default_followers_per_process

STAMP = re.compile(r'^\[\w+\] \[(\d+\.\d+)\] ')


def step_cost(n, duration, per_process, executor='events', domain=None, transport='per-robot'):
    """One lockstep run of ``n`` followers; return ms per step and CPU ms per step."""
    per = per_process or default_followers_per_process(n)
    with Team(n, executor, figure_eight=True, domain=domain) as team:
        tags = team.start_followers(per, lockstep=True, team_transport=transport == 'team')
        team.start('virtual_leader', 'virtual_leader', (),
                   ['-p', 'lockstep:=true', '-p', 'use_sim_time:=true'])
        team.start('plant_simulator', 'plant_simulator', (),
                   ['-p', 'mode:=lockstep', '-p', f'duration:={duration}'])
        if not team.wait_log('plant_simulator', 'starting lockstep', 180):
            sys.exit(f"no start; simulator log:\n{team.log('plant_simulator')[-2000:]}")
        cpu0 = _cpu(team)
        ok = team.wait_log('plant_simulator', 'lockstep speed', 120 + 60 * duration)
        cpu = {tag: value - cpu0[tag] for tag, value in _cpu(team).items()}
        log = team.log('plant_simulator')
        if not ok:
            sys.exit(f'no speed line; simulator log:\n{log[-2000:]}')
        steps, sim, wall = SPEED.search(log).groups()
        steps, wall = int(steps), float(wall)
    return {'followers': n, 'per_process': per, 'processes': len(tags),
            'ms_per_step': wall / steps * 1e3, 'realtime_factor': float(sim) / wall,
            'timeouts': 'no voltages from' in log,
            'cpu_ms_per_step': {'simulator': cpu['plant_simulator'] / steps * 1e3,
                                'leader': cpu['virtual_leader'] / steps * 1e3,
                                'followers': sum(cpu[t] for t in tags) / steps * 1e3}}


def _stamps(text, needle):
    return [float(m.group(1)) for line in text.splitlines() if needle in line
            for m in [STAMP.match(line)] if m]


def whole_run(output, run_args=('1', '--lockstep', '--no-progress')):
    """One whole ``wmr-formation run``; return its phases (s) and CPU (s)."""
    exe = str(Path(sys.executable).with_name('wmr-formation'))
    before = os.times()
    t0 = time.time()
    proc = subprocess.run([exe, 'run', *run_args, '--output', str(output)],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    t_end = time.time()
    after = os.times()
    if proc.returncode != 0:
        sys.exit(f'run failed ({proc.returncode}):\n{proc.stdout[-3000:]}')
    logs = {p.name: p.read_text() for p in (Path(output) / 'logs').glob('*.log')}
    sim = logs['plant_simulator.log']
    t_start = _stamps(sim, 'starting lockstep')[0]
    t_stepped = _stamps(sim, 'lockstep speed')[0]
    exits = [t for text in logs.values() for t in _stamps(text, 'exiting')
             + _stamps(text, 'controller states written') + _stamps(text, 'record of')]
    t_stopped = max([t_stepped] + exits)
    steps, simulated, stepping = SPEED.search(sim).groups()
    metrics = json.loads((Path(output) / 'metrics.json').read_text())
    rms = [f['rms_e1'] for f in metrics['followers']]
    return {'wall_s': t_end - t0, 'startup_s': t_start - t0, 'stepping_s': float(stepping),
            'stepping_log_s': t_stepped - t_start, 'stop_s': t_stopped - t_stepped,
            'results_s': t_end - t_stopped, 'steps': int(steps),
            'cpu_s': (after.children_user - before.children_user)
            + (after.children_system - before.children_system),
            'mean_rms_e1': sum(rms) / len(rms)}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--followers', default='4,8,32')
    parser.add_argument('--duration', type=float, default=10.0, help='simulated s per run')
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--per-process', type=int, default=0,
                        help='followers per process (0: the bringup default)')
    parser.add_argument('--executor', choices=('events', 'single'), default='events')
    parser.add_argument('--whole', type=int, default=1,
                        help='runs of the whole `run 1 --lockstep` (0: none)')
    parser.add_argument('--run-args', default='1 --lockstep --no-progress',
                        help='arguments of the whole run')
    parser.add_argument('--domain', type=int, help='ROS_DOMAIN_ID (default: a free one)')
    parser.add_argument('--transport', choices=('per-robot', 'team'), default='per-robot',
                        help="'team': /team/poses and /team/wheel_voltages (follower_team); "
                        'pass --transport team in --run-args for the whole run')
    parser.add_argument('--json', help='write all runs to this file')
    args = parser.parse_args()
    facts = machine()
    print(f"{facts['date']}, nproc {facts['nproc']}, {facts['cpu']}, load {facts['loadavg']}")
    report = {'machine': facts, 'args': vars(args), 'step_cost': {}, 'whole': []}
    if args.followers:
        print(f'\nfigure-eight grid team, {args.duration} s simulated per run, median of '
              f'{args.repeat}, executor {args.executor}\n')
        print('| followers | processes | ms per 20 ms step | x real time | CPU ms/step '
              'simulator | leader | followers | CPU ms/step per follower |')
        print('|---|---|---|---|---|---|---|---|')
    for n in (int(x) for x in args.followers.split(',') if x):
        runs = [step_cost(n, args.duration, args.per_process, args.executor, args.domain,
                          args.transport)
                for _ in range(args.repeat)]
        report['step_cost'][n] = runs

        def med(key, sub=None):
            return median_of(runs, key, sub)
        print(f"| {n} | {runs[0]['processes']} x {runs[0]['per_process']} "
              f"| {med('ms_per_step'):.2f} | {med('realtime_factor'):.2f} "
              f"| {med('cpu_ms_per_step', 'simulator'):.2f} "
              f"| {med('cpu_ms_per_step', 'leader'):.2f} "
              f"| {med('cpu_ms_per_step', 'followers'):.2f} "
              f"| {med('cpu_ms_per_step', 'followers') / n:.3f} |"
              + (' (a step timed out)' if any(r['timeouts'] for r in runs) else ''),
              flush=True)
    work = Path(tempfile.mkdtemp(prefix='wmr_cost_'))
    for i in range(args.whole):
        run_args = args.run_args.split() + (['--domain-id', str(args.domain)]
                                            if args.domain is not None else [])
        r = whole_run(work / str(i), run_args)
        report['whole'].append(r)
        print(f'\nwhole `wmr-formation run {args.run_args}`, run {i + 1}: wall '
              f"{r['wall_s']:.2f} s = start-up {r['startup_s']:.2f} + stepping "
              f"{r['stepping_log_s']:.2f} ({r['stepping_s'] / r['steps'] * 1e3:.3f} ms/step, "
              f"{r['steps']} steps) + stop {r['stop_s']:.2f} + results and figures "
              f"{r['results_s']:.2f} s; CPU {r['cpu_s']:.1f} s; mean rms_e1 "
              f"{r['mean_rms_e1']:.6f}", flush=True)
    write_report(args.json, report)


if __name__ == '__main__':
    main()
