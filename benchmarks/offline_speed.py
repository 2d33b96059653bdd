"""
Whole ``simulate --scenario 1 --no-figures`` against the numpy reference, in one run.

    .venv/bin/python benchmarks/offline_speed.py [--repeat 5] [--reference-repeat 1]

Issue #21 item 5: the same command, whole process (start-up, simulation, result files),
once with the compiled kernel the package uses (ahead-of-time extension, else numba) and
once with the numpy reference implementation of the same equations
(``WMR_FORMATION_NO_AOT=1 WMR_FORMATION_NO_NUMBA=1``: plain numpy, one robot step after the
other, the path the kernel is checked against), interleaved, so that both see the same
machine.  Prints each wall time, the medians and the ratio (goal >= 30 x).
"""

import argparse
import os
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import time

from harness import machine, write_report

REFERENCE_ENV = {'WMR_FORMATION_NO_AOT': '1', 'WMR_FORMATION_NO_NUMBA': '1'}


def wall(cmd, env):
    """Wall time (s) of one whole command."""
    start = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    return time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--repeat', type=int, default=5, help='runs of the compiled command')
    parser.add_argument('--reference-repeat', type=int, default=1,
                        help='runs of the numpy reference (each ~25 s here)')
    parser.add_argument('--json')
    args = parser.parse_args()
    exe = str(Path(sys.executable).with_name('wmr-formation'))
    out = tempfile.mkdtemp(prefix='wmr_offline_speed_')
    cmd = [exe, 'simulate', '--scenario', '1', '--no-figures', '--output', out]
    compiled_env = {k: v for k, v in os.environ.items() if k not in REFERENCE_ENV}
    reference_env = {**compiled_env, **REFERENCE_ENV}
    facts = machine()
    print(f"{facts['date']}, nproc {facts['nproc']}, load {facts['loadavg']}: "
          f"{' '.join(cmd[1:])}", flush=True)
    wall(cmd, compiled_env)   # fills the OS file cache
    compiled, reference = [], []
    for k in range(max(args.repeat, args.reference_repeat)):
        if k < args.repeat:
            compiled.append(wall(cmd, compiled_env))
        if k < args.reference_repeat:
            reference.append(wall(cmd, reference_env))
    c, r = statistics.median(compiled), statistics.median(reference)
    print(f"compiled (the package's default): {', '.join(f'{x:.2f}' for x in compiled)} s; "
          f'median {c:.2f} s')
    print(f"numpy reference: {', '.join(f'{x:.2f}' for x in reference)} s; median {r:.2f} s")
    print(f'ratio {r / c:.1f} x (goal >= 30 x)')
    write_report(args.json, {'machine': facts, 'compiled_s': compiled, 'reference_s': reference,
                             'ratio': r / c})
    return 0


if __name__ == '__main__':
    sys.exit(main())
