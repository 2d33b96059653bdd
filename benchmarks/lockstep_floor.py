"""
Transport floor of a lockstep step: the team's messages with no work in the nodes.

    .venv/bin/python benchmarks/lockstep_floor.py --followers 4,8,32 --duration 10 \
        [--repeat 3] [--per-process -1] [--json F]

The same processes, topics, message types and QoS as ``wmr-formation run --lockstep``
in the bringup's default layout (one ``follower_team``-like process per core), but
every node only forwards stamps: the *simulator* publishes ``/clock`` and every
robot's ``PoseStamped``, then waits for every robot's ``wheel_voltages``; the
*leader* answers each ``/clock`` tick with one ``MultiDOFJointTrajectory`` on
``/leader/reference``; each *follower* answers its pose with a ``Float64MultiArray``
once it holds the reference of the same step.  No control law, no supervisor, no
plant, no recording: what is left is rclpy (executor, message conversion) and Fast
DDS (publish, delivery, wake-ups) for the deliveries of one step.  Compare with
``lockstep_cost.py`` (the real nodes, same layout) run right after it.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

from harness import child_env, cpu_seconds, free_domain_id, machine, write_report

SKIP_STEPS = 100   # steps left out at the start (discovery burst, first allocations)


def _context(executor):
    import rclpy
    from wmr_formation_ros.ros.runtime import make_executor
    rclpy.init()
    return rclpy, make_executor(kind=executor)


def _stamp(msg_stamp, k, period_ns):
    msg_stamp.sec, msg_stamp.nanosec = divmod(k * period_ns, 1_000_000_000)


def _step_of(stamp, period_ns):
    return (stamp.sec * 1_000_000_000 + stamp.nanosec) // period_ns


def simulator(args):
    """Publish the clock and every pose of step k, wait for every voltage, go on."""
    from geometry_msgs.msg import PoseStamped
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray
    from wmr_formation_ros.interface import contract
    from wmr_formation_ros.ros import qos
    rclpy, ex = _context(args.executor)
    node = rclpy.create_node('plant_simulator')
    ex.add_node(node)
    robots = args.robots.split(',')
    period = 20_000_000
    clock_pub = node.create_publisher(Clock, contract.CLOCK.name, qos.CLOCK_PUB)
    pose_pubs = [node.create_publisher(PoseStamped, contract.POSE.of(r), qos.POSE)
                 for r in robots]
    poses = [PoseStamped() for _ in robots]
    for msg in poses:
        msg.header.frame_id = 'world'
        msg.pose.orientation.w = 1.0
    tick = Clock()
    state = {'k': 0, 'pending': set(range(len(robots))), 't': [], 'done': False}

    def publish_step():
        k = state['k']
        _stamp(tick.clock, k, period)
        clock_pub.publish(tick)
        for pub, msg in zip(pose_pubs, poses):
            _stamp(msg.header.stamp, k, period)
            pub.publish(msg)

    def on_voltages(i):
        def callback(_msg):
            state['pending'].discard(i)
            if not state['pending'] and not state['done']:
                state['t'].append(time.perf_counter())
                state['k'] += 1
                state['pending'] = set(range(len(robots)))
                if len(state['t']) > SKIP_STEPS + args.steps:
                    state['done'] = True
                    return
                publish_step()
        return callback
    for i, r in enumerate(robots):
        node.create_subscription(Float64MultiArray, contract.WHEEL_VOLTAGES.of(r),
                                 on_voltages(i),
                                 qos.requested(contract.WHEEL_VOLTAGES, lockstep=True))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (
            all(p.get_subscription_count() for p in pose_pubs)
            and all(node.count_publishers(contract.WHEEL_VOLTAGES.of(r)) for r in robots)
            and clock_pub.get_subscription_count()
            and node.count_publishers(contract.REFERENCE.name)):
        ex.spin_once(timeout_sec=0.05)
    time.sleep(1.0)
    publish_step()
    cpu0 = None
    end = time.monotonic() + 10 * args.steps * 0.02 + 60
    while not state['done'] and time.monotonic() < end:
        ex.spin_once(timeout_sec=1.0)
        if cpu0 is None and len(state['t']) >= SKIP_STEPS:
            cpu0 = cpu_seconds(os.getpid())
    t = state['t'][SKIP_STEPS:]
    report = {'steps': len(t) - 1,
              'ms_per_step': (t[-1] - t[0]) / (len(t) - 1) * 1e3 if len(t) > 1 else None,
              'sim_cpu_ms_per_step': (cpu_seconds(os.getpid()) - (cpu0 or 0.0))
              / max(1, len(t) - 1) * 1e3}
    with open(args.out, 'w') as stream:
        json.dump(report, stream)
    node.destroy_node()
    rclpy.try_shutdown()


def leader(args):
    """Answer every /clock tick with one reference stamped at its time."""
    from rosgraph_msgs.msg import Clock
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    from wmr_formation_ros.core.leader import Reference
    from wmr_formation_ros.interface import contract
    from wmr_formation_ros.ros import qos
    from wmr_formation_ros.ros.conversions import reference_to_msg
    import numpy as np
    rclpy, ex = _context(args.executor)
    node = rclpy.create_node('virtual_leader')
    ex.add_node(node)
    pub = node.create_publisher(MultiDOFJointTrajectory, contract.REFERENCE.name,
                                qos.REFERENCE_PUB)
    zero = np.zeros(3)
    msg = reference_to_msg(Reference(0.0, zero, zero, zero), 0, 'world')

    window = _CpuWindow()

    def on_clock(tick):
        msg.header.stamp = tick.clock
        pub.publish(msg)
        window.at(_step_of(tick.clock, 20_000_000))
    node.create_subscription(Clock, contract.CLOCK.name, on_clock,
                             qos.requested(contract.CLOCK, lockstep=True))
    _spin_until_done(ex, args.done)
    window.save(args.out)
    node.destroy_node()
    rclpy.try_shutdown()


def team(args):
    """Followers of one process: answer each pose once the step's reference is held."""
    from geometry_msgs.msg import PoseStamped
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    from wmr_formation_ros.interface import contract
    from wmr_formation_ros.ros import qos
    rclpy, ex = _context(args.executor)
    period = 20_000_000
    window = _CpuWindow()
    for robot in args.robots.split(','):
        node = rclpy.create_node('follower_controller', namespace=f'/{robot}')
        ex.add_node(node)
        pub = node.create_publisher(Float64MultiArray, contract.WHEEL_VOLTAGES.name,
                                    qos.VOLTAGES)
        held = {'ref': -1, 'pose': None, 'msg': Float64MultiArray(data=[0.0, 0.0])}

        def answer(held=held, pub=pub):
            if held['pose'] is not None and held['ref'] >= held['pose']:
                held['pose'] = None
                pub.publish(held['msg'])

        def on_reference(msg, held=held, answer=answer):
            held['ref'] = _step_of(msg.header.stamp, period)
            answer()

        def on_pose(msg, held=held, answer=answer):
            k = held['pose'] = _step_of(msg.header.stamp, period)
            answer()
            window.at(k)
        node.create_subscription(MultiDOFJointTrajectory, contract.REFERENCE.name,
                                 on_reference,
                                 qos.requested(contract.REFERENCE, lockstep=True))
        node.create_subscription(PoseStamped, contract.POSE.name, on_pose,
                                 qos.requested(contract.POSE, lockstep=True))
    _spin_until_done(ex, args.done)
    window.save(args.out)
    rclpy.try_shutdown()


class _CpuWindow:
    """This process's CPU time from step SKIP_STEPS to the last step it saw."""

    def __init__(self):
        self.first = self.last = None

    def at(self, k):
        if k >= SKIP_STEPS:
            now = (k, cpu_seconds(os.getpid()))
            self.first = self.first or now
            self.last = now

    def save(self, path):
        steps = self.last[0] - self.first[0] if self.first else 0
        with open(path, 'w') as stream:
            json.dump({'cpu_ms_per_step': (self.last[1] - self.first[1]) / steps * 1e3
                       if steps else None}, stream)


def _spin_until_done(ex, done):
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and not os.path.exists(done):
        ex.spin_once(timeout_sec=0.05)


def run_once(n, per_process, steps, executor):
    """One floor run of ``n`` followers; return its figures."""
    robots = [f'follower_{i + 1}' for i in range(n)]
    groups = [robots[i:i + per_process] for i in range(0, n, per_process)]
    work = tempfile.mkdtemp(prefix='wmr_floor_')
    done, out = os.path.join(work, 'done'), os.path.join(work, 'sim.json')
    env = child_env(free_domain_id(), os.path.join(work, 'log'))
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [os.path.dirname(os.path.dirname(
        os.path.abspath(__file__))), env.get('PYTHONPATH')]))
    base = [sys.executable, os.path.abspath(__file__), '--executor', executor,
            '--done', done, '--steps', str(steps)]
    outs = {f'team_{j}': os.path.join(work, f'team_{j}.json') for j in range(len(groups))}
    outs['leader'] = os.path.join(work, 'leader.json')
    procs = {f'team_{j}': subprocess.Popen(
        base + ['--role', 'team', '--robots', ','.join(g), '--out', outs[f'team_{j}']],
        env=env) for j, g in enumerate(groups)}
    procs['leader'] = subprocess.Popen(base + ['--role', 'leader', '--out', outs['leader']],
                                       env=env)
    sim = subprocess.Popen(base + ['--role', 'simulator', '--robots', ','.join(robots),
                                   '--out', out], env=env)
    try:
        sim.wait(600)
    finally:
        open(done, 'w').close()
        for p in procs.values():
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()
    with open(out) as stream:
        report = json.load(stream)
    cpu = {}
    for tag, path in outs.items():
        with open(path) as stream:
            cpu[tag] = json.load(stream)['cpu_ms_per_step']
    report.update({'followers': n, 'per_process': per_process,
                   'leader_cpu_ms_per_step': cpu.pop('leader'),
                   'team_cpu_ms_per_step': sum(cpu.values())})
    return report


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--followers', default='4,8,32')
    parser.add_argument('--duration', type=float, default=10.0, help='simulated s measured')
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--per-process', type=int, default=-1,
                        help='followers per process (-1: the bringup default)')
    parser.add_argument('--executor', choices=('events', 'single'), default='events')
    parser.add_argument('--json')
    parser.add_argument('--role', choices=('simulator', 'leader', 'team'),
                        help=argparse.SUPPRESS)
    parser.add_argument('--robots', help=argparse.SUPPRESS)
    parser.add_argument('--out', help=argparse.SUPPRESS)
    parser.add_argument('--done', help=argparse.SUPPRESS)
    parser.add_argument('--steps', type=int, default=500, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role:
        {'simulator': simulator, 'leader': leader, 'team': team}[args.role](args)
        return 0
    from wmr_formation_ros.bringup.team import default_followers_per_process
    facts = machine()
    steps = int(round(args.duration / 0.02))
    print(f"{facts['date']}, nproc {facts['nproc']}, load {facts['loadavg']}, "
          f'{steps} steps measured after {SKIP_STEPS}, median of {args.repeat}')
    print('\n| followers | layout | floor ms per step | x real time | CPU ms per step: '
          'simulator / leader / followers |')
    print('|---|---|---|---|---|')
    out = []
    for n in (int(x) for x in args.followers.split(',')):
        per = args.per_process if args.per_process > 0 else default_followers_per_process(n)
        runs = [run_once(n, per, steps, args.executor) for _ in range(args.repeat)]
        out.append({'followers': n, 'per_process': per, 'runs': runs})
        med = {key: statistics.median(r[key] for r in runs)
               for key in ('ms_per_step', 'sim_cpu_ms_per_step', 'leader_cpu_ms_per_step',
                           'team_cpu_ms_per_step')}
        print(f"| {n} | {-(-n // per)} x {per} | {med['ms_per_step']:.2f} "
              f"| {20.0 / med['ms_per_step']:.1f} | {med['sim_cpu_ms_per_step']:.2f} / "
              f"{med['leader_cpu_ms_per_step']:.2f} / {med['team_cpu_ms_per_step']:.2f} |",
              flush=True)
    write_report(args.json, {'machine': facts, 'args': vars(args), 'runs': out})
    return 0


if __name__ == '__main__':
    sys.exit(main())
