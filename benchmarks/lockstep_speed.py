"""
Lockstep speed over ROS 2: simulated seconds per wall second for growing teams.

    .venv/bin/python benchmarks/lockstep_speed.py --followers 4,8,16 --duration 20 \
        --repeat 3 [--executor events|single] [--per-process K]

Starts the followers (lockstep), the leader (lockstep, sim time) and the plant
simulator (mode lockstep) directly (no bringup monitor), reads the simulator's
``lockstep speed`` log line (wall time from step 0 to the last step) and the CPU
seconds every process used; prints medians over ``--repeat`` runs as markdown.
"""

import argparse
import sys

from harness import (LOCKSTEP_SPEED as SPEED, machine, median_of, Team, team_cpu as sample,
                     write_report)


def run_once(n, duration, executor, per_process):
    """One lockstep run; return (ms per step, x real time, cpu s per step by role)."""
    with Team(n, executor) as team:
        tags = team.start_followers(per_process, lockstep=True)
        team.start('virtual_leader', 'virtual_leader', (),
                   ['-p', 'lockstep:=true', '-p', 'use_sim_time:=true'])
        team.start('plant_simulator', 'plant_simulator', (),
                   ['-p', 'mode:=lockstep', '-p', f'duration:={duration}'])
        team.wait_log('plant_simulator', 'starting lockstep', 120)
        cpu0 = sample(team)
        ok = team.wait_log('plant_simulator', 'lockstep speed', 60 + 40 * duration)
        cpu = {tag: value - cpu0[tag] for tag, value in sample(team).items()}
        log = team.log('plant_simulator')
        if not ok:
            sys.exit(f'no speed line; simulator log:\n{log[-2000:]}')
        steps, sim, wall = SPEED.search(log).groups()
        steps, sim, wall = int(steps), float(sim), float(wall)
        if 'no voltages from' in log:
            print('warning: a step timed out', file=sys.stderr)
    followers = [cpu[t] for t in tags]
    return {'ms_per_step': wall / steps * 1e3, 'realtime_factor': sim / wall,
            'cpu_ms_per_step': {'simulator': cpu['plant_simulator'] / steps * 1e3,
                                'leader': cpu['virtual_leader'] / steps * 1e3,
                                'followers_total': sum(followers) / steps * 1e3},
            'note': 'process CPU from the start of stepping to the end'}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--followers', default='4,8,16')
    parser.add_argument('--duration', type=float, default=20.0, help='simulated s per run')
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--executor', choices=('events', 'single'), default='events')
    parser.add_argument('--per-process', type=int, default=1,
                        help='followers per process (> 1: follower_team processes)')
    parser.add_argument('--json', help='write all runs to this file')
    args = parser.parse_args()
    facts = machine()
    print(f"{facts['date']}, nproc {facts['nproc']}, {facts['cpu']}, load {facts['loadavg']}")
    print(f'executor {args.executor}, {args.per_process} follower(s) per process, '
          f'{args.duration} s simulated per run, median of {args.repeat}\n')
    print('| followers | ms per 20 ms step | x real time | CPU ms/step sim | leader '
          '| followers |')
    print('|---|---|---|---|---|---|')
    report = {'machine': facts, 'args': vars(args), 'runs': {}}
    for n in (int(x) for x in args.followers.split(',')):
        runs = [run_once(n, args.duration, args.executor, args.per_process)
                for _ in range(args.repeat)]
        report['runs'][n] = runs

        def med(key, sub=None):
            return median_of(runs, key, sub)
        print(f"| {n} | {med('ms_per_step'):.2f} | {med('realtime_factor'):.2f} "
              f"| {med('cpu_ms_per_step', 'simulator'):.2f} "
              f"| {med('cpu_ms_per_step', 'leader'):.2f} "
              f"| {med('cpu_ms_per_step', 'followers_total'):.2f} |", flush=True)
    write_report(args.json, report)


if __name__ == '__main__':
    main()
