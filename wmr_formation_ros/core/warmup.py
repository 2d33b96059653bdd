"""
Compile every kernel of :mod:`.kernel` once and store it in numba's on-disk cache.

``python -m wmr_formation_ros.core.warmup`` (run by ``make venv`` after installing)
makes the first start of every node and tool load the compiled code instead of
compiling it (a node's first step would otherwise take seconds).  Without numba it
does nothing.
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


def main():
    """Entry point: print what was done."""
    seconds = warm_up()
    print(f'numba kernels compiled or loaded from the cache in {seconds:.1f} s')


if __name__ == '__main__':
    main()
