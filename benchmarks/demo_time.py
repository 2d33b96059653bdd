"""
Wall time of the whole ``wmr-formation run 1 --lockstep`` command, as ``make demo`` runs it.

    .venv/bin/python benchmarks/demo_time.py --repeat 3 [-- RUN_ARGS]

Runs ``.venv/bin/wmr-formation run RUN_ARGS --output <tmp>/<i>`` (default
``1 --lockstep``, i.e. exactly the first command of ``make demo``, progress bar
included) ``--repeat`` times one after the other and prints, per run and as
medians: the wall time of the whole command (start-up, discovery, stepping,
shutdown, metrics and figures: what ``time`` shows), its user + system CPU
(children included), and the stepping time the simulator logs
(``lockstep speed``: from step 0 to the last step), so that
start-up + shutdown = wall - stepping.
"""

import argparse
import json
import os
from pathlib import Path
import re
import statistics
import subprocess
import sys
import tempfile
import time

from harness import machine

SPEED = re.compile(r'lockstep speed: (\d+) steps \(([\d.]+) s simulated\) in ([\d.]+) s wall')


def run_once(run_args, output):
    """One command; return wall s, CPU s, stepping s, simulated s, metrics summary."""
    exe = str(Path(sys.executable).with_name('wmr-formation'))
    before = os.times()
    start = time.perf_counter()
    proc = subprocess.run([exe, 'run', *run_args, '--output', str(output)],
                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    wall = time.perf_counter() - start
    after = os.times()
    if proc.returncode != 0:
        sys.exit(f'run failed ({proc.returncode}):\n{proc.stdout[-3000:]}')
    cpu = (after.children_user - before.children_user) + \
        (after.children_system - before.children_system)
    logs = ''.join(p.read_text() for p in (Path(output) / 'logs').glob('*.log'))
    match = SPEED.search(logs)
    steps, sim, stepping = (int(match.group(1)), float(match.group(2)),
                            float(match.group(3))) if match else (0, float('nan'),
                                                                  float('nan'))
    metrics = json.loads((Path(output) / 'metrics.json').read_text())
    rms = [f['rms_e1'] for f in metrics['followers']]
    return {'wall_s': wall, 'cpu_s': cpu, 'stepping_s': stepping, 'steps': steps,
            'simulated_s': sim, 'mean_rms_e1': sum(rms) / len(rms),
            'timeouts': 'no voltages from' in logs}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--json', help='write all runs to this file')
    parser.add_argument('run_args', nargs=argparse.REMAINDER)
    args = parser.parse_args()
    run_args = [a for a in args.run_args if a != '--'] or ['1', '--lockstep']
    facts = machine()
    print(f"{facts['date']}, nproc {facts['nproc']}, load {facts['loadavg']}: "
          f"wmr-formation run {' '.join(run_args)}, {args.repeat} runs", flush=True)
    work = Path(tempfile.mkdtemp(prefix='wmr_demo_'))
    runs = []
    for i in range(args.repeat):
        r = run_once(run_args, work / str(i))
        runs.append(r)
        print(f"run {i + 1}: wall {r['wall_s']:.2f} s, CPU {r['cpu_s']:.1f} s, stepping "
              f"{r['stepping_s']:.2f} s ({r['steps']} steps, "
              f"{r['stepping_s'] / max(r['steps'], 1) * 1e3:.3f} ms/step), rest "
              f"{r['wall_s'] - r['stepping_s']:.2f} s, {r['simulated_s'] / r['wall_s']:.2f} x "
              f"real time, mean rms_e1 {r['mean_rms_e1']:.6f}"
              + (', TIMEOUT in a step' if r['timeouts'] else ''), flush=True)

    def med(key):
        return statistics.median(r[key] for r in runs)
    print(f"median: wall {med('wall_s'):.2f} s, stepping {med('stepping_s'):.2f} s, CPU "
          f"{med('cpu_s'):.1f} s, {runs[0]['simulated_s'] / med('wall_s'):.2f} x real time "
          f"(load after: {Path('/proc/loadavg').read_text().split()[:3]})")
    if args.json:
        with open(args.json, 'w') as stream:
            json.dump({'machine': facts, 'run_args': run_args, 'runs': runs}, stream, indent=2)


if __name__ == '__main__':
    main()
