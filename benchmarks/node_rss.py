"""
Memory of every node process of a ``wmr-formation run`` while it runs (VmRSS).

    .venv/bin/python benchmarks/node_rss.py [--no-numba] [--every 0.5] -- \
        1 --lockstep --duration 20 --no-progress [--followers-per-process 4]

Runs ``wmr-formation run ARGS`` (``--output`` defaults to a temporary directory),
samples ``/proc/<pid>/status`` of each node process (the command's children that
run ``wmr_formation_ros.nodes.*``) every ``--every`` s and prints, per process,
the node executable, its arguments (the robots of a ``follower_team``), VmRSS
at the last sample taken before the process exited (steady state, MiB), the peak
VmRSS over the samples and VmHWM (the kernel's high-water mark) at that sample.
``--no-numba`` runs the team without numba: ``WMR_FORMATION_NO_NUMBA=1`` (the
core's switch) and a stub ``numba`` package first on ``PYTHONPATH`` whose import
raises ImportError, so that no module can load it (the numpy paths run).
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

from harness import machine

FIELDS = ('VmRSS', 'VmHWM', 'RssAnon', 'RssFile', 'RssShmem')


def status(pid):
    """Memory fields of ``/proc/<pid>/status`` in MiB (``{}`` if the process is gone)."""
    try:
        text = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return {}
    out = {}
    for name in FIELDS:
        match = re.search(rf'^{name}:\s+(\d+) kB', text, re.M)
        if match:
            out[name] = int(match.group(1)) / 1024.0
    return out


def children(pid):
    """Process ids of the direct children of ``pid``."""
    try:
        tasks = Path(f'/proc/{pid}/task').iterdir()
        kids = set()
        for task in tasks:
            kids.update(int(x) for x in (task / 'children').read_text().split())
        return kids
    except OSError:
        return set()


def node_of(pid):
    """Return ``(executable, arguments)`` of a node process, None for other processes."""
    try:
        argv = Path(f'/proc/{pid}/cmdline').read_bytes().decode().split('\0')
    except OSError:
        return None
    for j, arg in enumerate(argv):
        if arg.startswith('wmr_formation_ros.nodes.'):
            rest = argv[j + 1:]
            plain = rest[:rest.index('--ros-args')] if '--ros-args' in rest else rest
            ns = [rest[k + 1] for k in range(len(rest) - 1) if rest[k] == '-r'
                  and rest[k + 1].startswith('__ns:=')]
            return arg.rsplit('.', 1)[1], ' '.join(plain + [n[6:] for n in ns])
    return None


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--no-numba', action='store_true',
                        help='run with WMR_FORMATION_NO_NUMBA=1')
    parser.add_argument('--every', type=float, default=0.5, help='s between samples')
    parser.add_argument('--json', help='write the figures to this file')
    parser.add_argument('run_args', nargs=argparse.REMAINDER,
                        help='arguments of `wmr-formation run` (after --)')
    args = parser.parse_args()
    run_args = [a for a in args.run_args if a != '--'] or ['1', '--lockstep', '--duration',
                                                           '20', '--no-progress']
    out = None
    if '--output' not in run_args:
        out = tempfile.mkdtemp(prefix='wmr_rss_')
        run_args += ['--output', out]
    env = dict(os.environ)
    if args.no_numba:
        env['WMR_FORMATION_NO_NUMBA'] = '1'
        stub = Path(tempfile.mkdtemp(prefix='wmr_no_numba_')) / 'numba'
        stub.mkdir()
        (stub / '__init__.py').write_text("raise ImportError('numba disabled (node_rss.py)')\n")
        env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(stub.parent),
                                                          env.get('PYTHONPATH')]))
    else:
        env.pop('WMR_FORMATION_NO_NUMBA', None)
    exe = str(Path(sys.executable).with_name('wmr-formation'))
    facts = machine()
    print(f"{facts['date']}, nproc {facts['nproc']}, load {facts['loadavg']}, "
          f"numba {'off' if args.no_numba else 'on'}: wmr-formation run {' '.join(run_args)}")
    proc = subprocess.Popen([exe, 'run', *run_args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    seen = {}   # pid -> {'node', 'args', 'last', 'peak'}
    while proc.poll() is None:
        for pid in children(proc.pid):
            if pid not in seen:
                node = node_of(pid)
                if node is None:
                    continue
                seen[pid] = {'node': node[0], 'args': node[1], 'last': {}, 'peak': 0.0}
            mem = status(pid)
            if mem:
                seen[pid]['last'] = mem
                seen[pid]['peak'] = max(seen[pid]['peak'], mem.get('VmRSS', 0.0))
        time.sleep(args.every)
    output = proc.stdout.read()
    if proc.returncode != 0:
        sys.exit(f'wmr-formation run failed ({proc.returncode}):\n{output[-3000:]}')
    print('\n| process | robots | VmRSS MiB (last sample) | peak VmRSS | VmHWM | RssAnon '
          '| RssFile |')
    print('|---|---|---|---|---|---|---|')
    for info in sorted(seen.values(), key=lambda i: (i['node'], i['args'])):
        last = info['last']
        print(f"| {info['node']} | {info['args']} | {last.get('VmRSS', float('nan')):.1f} "
              f"| {info['peak']:.1f} | {last.get('VmHWM', float('nan')):.1f} "
              f"| {last.get('RssAnon', float('nan')):.1f} "
              f"| {last.get('RssFile', float('nan')):.1f} |")
    if args.json:
        with open(args.json, 'w') as stream:
            json.dump({'machine': facts, 'run_args': run_args, 'no_numba': args.no_numba,
                       'processes': list(seen.values())}, stream, indent=2)


if __name__ == '__main__':
    main()
