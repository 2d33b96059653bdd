"""
Compile every kernel of :mod:`.kernel`: into numba's on-disk cache and the extension.

``python -m wmr_formation_ros.core.warmup`` (run by ``make venv`` after installing;
after a colcon build run it with the installed package) makes the first start of
every node and tool load compiled code instead of compiling it (a node's first
step would otherwise take seconds): it builds the ahead-of-time extension
(:mod:`.aot`; nodes and ``simulate`` then never import numba) and fills numba's
cache for the parallel batch of the tools.  Without numba it does nothing;
``--no-aot`` skips the extension.
"""

import time

import numpy as np


def warm_up():
    """Run each compiled function once on a tiny problem; return the seconds it took."""
    from . import batch, kernel
    from .controllers import build_controller
    from .simulation import Scenario
    start = time.perf_counter()
    if not kernel.COMPILED:
        return 0.0
    sc = Scenario.load(1, 'default')
    member = batch.Member.from_scenario(sc, 'proposed')
    batch.run([member], 0.04, parallel=False)
    batch.run([member], 0.04, parallel=True)
    batch.run([member], 0.04, record=True, parallel=False)
    for kind in ('proposed', 'comparison'):
        ctrl = build_controller(sc.follower_params(sc.robots[0]), [1.5], [0.3], kind)
        ctrl.step(np.zeros((1, 3)), np.zeros(2), np.zeros(2), np.zeros(2), 0.0)
    from .simulation import World
    World(sc.simulator_params(), sc.initial_poses()).advance(np.zeros((4, 2)), 0.02)
    return time.perf_counter() - start


def ensure_extension():
    """
    Build the extension when it is missing or stale and numba can; return its state.

    Returns ``'current'``, ``'built'`` or ``'unavailable: <why>'``.
    """
    from . import aot, kernel
    if kernel.BACKEND == 'aot':
        return 'current'
    try:
        aot.build()
    except Exception as exc:  # noqa: BLE001 - the JIT path still works; say why
        return f'unavailable: {type(exc).__name__}: {exc}'
    return 'built'


def main(argv=None):
    """Entry point: fill numba's cache (in a child without the extension), then build it."""
    import argparse
    import os
    import subprocess
    import sys
    parser = argparse.ArgumentParser(prog='python -m wmr_formation_ros.core.warmup')
    parser.add_argument('--no-aot', action='store_true',
                        help="only fill numba's cache, do not build the extension")
    args = parser.parse_args(argv)
    env = dict(os.environ, WMR_FORMATION_NO_AOT='1')
    code = 'from wmr_formation_ros.core.warmup import warm_up; print(f"{warm_up():.1f}")'
    seconds = subprocess.run([sys.executable, '-c', code], env=env, check=True,
                             capture_output=True, text=True).stdout.strip()
    print(f'numba kernels compiled or loaded from the cache in {seconds} s')
    if args.no_aot:
        return
    from . import aot
    start = time.perf_counter()
    try:
        path = aot.build()
    except Exception as exc:  # noqa: BLE001 - the JIT path still works; say why
        print(f'kernel extension not built ({type(exc).__name__}: {exc}); '
              "the nodes use numba's cache")
        return
    print(f'kernel extension {path} built in {time.perf_counter() - start:.1f} s')


if __name__ == '__main__':
    main()
