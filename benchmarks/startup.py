"""
Whole-process time of ``wmr-formation simulate --scenario 1 --no-figures`` (start-up included).

    .venv/bin/python benchmarks/startup.py --repeat 5 [-- SIMULATE_ARGS]

Runs the ``wmr-formation`` next to this interpreter ``--repeat`` times (after one
unmeasured run that fills the OS file cache) and prints each wall time and the
median, what ``time`` shows for the command.  Also prints the kernel back-end the
command used and whether it imported numba and rclpy (``-X importtime`` of one
extra run), which is where the start-up went before issue #12.
"""

import argparse
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import time

from harness import machine


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--repeat', type=int, default=5)
    parser.add_argument('args', nargs=argparse.REMAINDER)
    args = parser.parse_args()
    extra = [a for a in args.args if a != '--'] or ['--scenario', '1', '--no-figures']
    exe = str(Path(sys.executable).with_name('wmr-formation'))
    out = tempfile.mkdtemp(prefix='wmr_startup_')
    cmd = [exe, 'simulate', *extra, '--output', out]
    facts = machine()
    print(f"{facts['date']}, nproc {facts['nproc']}, load {facts['loadavg']}: "
          f"{' '.join(cmd[1:])}", flush=True)
    subprocess.run(cmd, check=True, capture_output=True)   # warm the file cache
    walls = []
    for _ in range(args.repeat):
        start = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        walls.append(time.perf_counter() - start)
    print('wall (s): ' + ', '.join(f'{w:.2f}' for w in walls)
          + f'; median {statistics.median(walls):.2f} s')
    trace = subprocess.run([sys.executable, '-X', 'importtime', exe, 'simulate', *extra,
                            '--output', out], check=True, capture_output=True, text=True)
    imported = {line.split('|')[-1].strip().split('.')[0]
                for line in trace.stderr.splitlines() if line.startswith('import time:')}
    backend = subprocess.run([sys.executable, '-c', 'from wmr_formation_ros.core import '
                              'kernel; print(getattr(kernel, "BACKEND", "jit"))'],
                             check=True, capture_output=True, text=True).stdout.strip()
    print(f'kernel back-end {backend}; imports numba: {"numba" in imported}, '
          f'rclpy: {"rclpy" in imported}')


if __name__ == '__main__':
    main()
