"""
Speed benchmarks of the offline simulator (``wmr-formation bench``).

Reports medians over ``--repeat`` runs of: Scenario 1 at full length (4 followers,
125.66 s simulated, 1 ms plant step); wall time per simulated second and
robot-steps per second of the batched compiled kernel (:func:`.core.batch.run`,
metrics accumulated in the kernel, robots in parallel) for growing teams, beside a
plain per-robot Python loop of the same core (one N=1 controller and plant per
robot) measured in the same run; and the cost of one controller step for one
follower.  Never part of the test suite's pass/fail.
"""

import json
import statistics
import time
import timeit

import numpy as np

from ..core import batch
from ..core import kernel as K
from ..core.controllers import build_controller
from ..core.leader import build_leader
from ..core.simulation import Scenario, simulate, World
from ..core.timing import to_ns


REPLICA_SPACING = 1e-3   # m between copies of Scenario 1's team in the scaling runs


def _median_time(fn, repeat):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def per_robot_loop(scenario, duration):
    """Run the closed loop robot by robot with N=1 core objects (the baseline)."""
    params = scenario.simulator_params()
    rho, theta = scenario.formation()
    poses = scenario.initial_poses()
    follower = scenario.follower_params(scenario.robots[0])
    ctrls = [build_controller(follower, rho[i:i + 1], theta[i:i + 1]) for i in range(len(rho))]
    worlds = [World(params, poses[i:i + 1]) for i in range(len(rho))]
    leader = build_leader(scenario.leader_params())
    period_ns = to_ns(float(params['control_period']))
    period = period_ns * 1e-9
    for k in range(int(round(duration * 1e9 / period_ns))):
        ref = leader.reference(k * period)
        for ctrl, world in zip(ctrls, worlds):
            out = ctrl.step(world.measure(), ref.z, ref.z_dot, ref.z_ddot, period if k else 0.0)
            world.advance(out.u, period)


def controller_step_us(number=2000, followers=1, packed=False):
    """
    Microseconds per follower of one proposed-controller step.

    ``packed``: the lean path (:meth:`FormationController.compute`), the caller writing
    each follower's input row from ten scalars as a node does from its messages;
    otherwise :meth:`FormationController.step` on arrays.
    """
    sc = Scenario.load(1)
    rho, theta = sc.formation()
    ctrl = build_controller(sc.follower_params(sc.robots[0]), np.resize(rho, followers),
                            np.resize(theta, followers))
    pose = np.resize(sc.initial_poses(), (followers, 3)).copy()
    zd, zero = np.zeros(2), np.zeros(2)
    ctrl.step(pose, zd, zero, zero, 0.0)
    inp = ctrl.inputs
    rows = [tuple(float(v) for v in pose[i]) for i in range(followers)]

    def packed_step():
        for i, (x, y, yaw) in enumerate(rows):
            row = inp[i]
            row[0], row[1], row[2] = x, y, yaw
            row[3], row[4], row[5], row[6], row[7], row[8] = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
            row[9] = 0.02
        return ctrl.compute()[:, 0:2]

    fn = packed_step if packed else (lambda: ctrl.step(pose, zd, zero, zero, 0.02))
    seconds = min(timeit.repeat(fn, number=number, repeat=5))
    return seconds / number * 1e6 / followers


def main(args):
    """Run the benchmarks and print a markdown table."""
    repeat = args.repeat
    report = {}
    sc1 = Scenario.load(1)
    simulate(sc1, 'proposed', duration=0.1)  # compile the numba kernel outside the timing
    report['scenario1_full_s'] = _median_time(lambda: simulate(sc1, 'proposed'), repeat)
    print(f'Scenario 1, full length ({sc1.duration:.2f} s simulated, 4 followers, '
          f'1 ms RK4 plant): median {report["scenario1_full_s"]:.3f} s wall over {repeat} runs')
    print(f'kernel back-end: {K.BACKEND}')
    report['kernel_backend'] = K.BACKEND
    report['controller_step_us'] = controller_step_us()
    print(f'proposed controller step, 1 follower: {report["controller_step_us"]:.1f} us')
    for n in (1, 4):
        key = f'controller_compute_us_per_follower_{n}'
        report[key] = controller_step_us(followers=n, packed=True)
        print(f'proposed controller, packed inputs (compute), {n} follower(s) per call: '
              f'{report[key]:.1f} us per follower')
    print('\n| followers | vectorized s/sim-s | robot-steps/s | per-robot loop s/sim-s '
          '| speed-up |')
    print('|---|---|---|---|---|')
    rows = []
    for n in (int(x) for x in args.sizes.split(',')):
        # copies 1 mm apart (2.5 m at 10000 followers): with the default 2 m per copy the
        # far copies start kilometres from their places, diverge at once and are skipped
        # by the kernel, which inflated the robot-steps per second of large teams
        team = sc1.replicated(n, spacing=REPLICA_SPACING)
        sim_s = args.sim_seconds
        member = batch.Member.from_scenario(team, 'proposed')
        batch.run([member], 0.1)   # compile outside the timing (parallel variant)
        wall = _median_time(lambda: batch.run([member], sim_s), repeat)
        diverged = int(batch.run([member], sim_s).acc[:, K.A_DIVERGED].sum())
        if diverged:
            raise RuntimeError(f'{diverged} of {n} followers diverged: the figure would '
                               'count skipped robots')
        steps = sim_s / 0.02 * n
        loop_s = min(sim_s, 20.0 / n) if n > 10 else sim_s
        loop = _median_time(lambda: per_robot_loop(team, loop_s), max(1, repeat // 2)) \
            if n <= 1000 else None
        row = {'followers': n, 'vectorized_s_per_sim_s': wall / sim_s,
               'robot_steps_per_s': steps / wall,
               'loop_s_per_sim_s': loop / loop_s if loop else None}
        rows.append(row)
        loop_txt = f'{row["loop_s_per_sim_s"]:.3f}' if loop else 'not run'
        ratio = f'{row["loop_s_per_sim_s"] / row["vectorized_s_per_sim_s"]:.1f}x' if loop else '-'
        print(f'| {n} | {row["vectorized_s_per_sim_s"]:.4f} | {row["robot_steps_per_s"]:.3g} '
              f'| {loop_txt} | {ratio} |', flush=True)
    report['scaling'] = rows
    if args.json:
        with open(args.json, 'w') as stream:
            json.dump(report, stream, indent=2)
    return 0
