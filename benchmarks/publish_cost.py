"""
CPU and wall time of one rclpy ``publish`` to readers in other processes.

    .venv/bin/python benchmarks/publish_cost.py [--readers 1,4] [--reliable 0,1] \
        [--count 1500]

One publisher process sends a ``geometry_msgs/PoseStamped`` every 2 ms to ``--readers``
subscriber processes (events executor, callbacks empty) and times each ``publish`` call:
the thread's CPU time (what a node pays per message, Fast DDS's synchronous send included)
and its wall time.  Run it with ``FASTDDS_BUILTIN_TRANSPORTS=SHM`` / ``UDPv4`` or
``RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS`` in the environment to compare transports and
publication modes (BENCHMARKS.md section 9).
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

from harness import child_env, free_domain_id, machine


def _qos(reliable):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                      reliability=(ReliabilityPolicy.RELIABLE if reliable
                                   else ReliabilityPolicy.BEST_EFFORT))


def reader(args):
    """Subscribe with empty callbacks until ``--seconds`` passed."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.experimental import EventsExecutor
    rclpy.init()
    node = rclpy.create_node(f'reader_{os.getpid()}')
    ex = EventsExecutor()
    ex.add_node(node)
    node.create_subscription(PoseStamped, 'pose', lambda _msg: None, _qos(args.reliable))
    end = time.monotonic() + args.seconds
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.1)
    rclpy.try_shutdown()


def publish_cost(readers, reliable, count, env):
    """Start ``readers`` reader processes, time ``count`` publishes; return (cpu, wall) us."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    procs = [subprocess.Popen([sys.executable, os.path.abspath(__file__), '--role', 'reader',
                               '--reliable', str(int(reliable)),
                               '--seconds', str(count * 0.004 + 60)], env=env)
             for _ in range(readers)]
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    try:
        node = rclpy.create_node('publisher', context=context)
        pub = node.create_publisher(PoseStamped, 'pose', _qos(reliable))
        deadline = time.monotonic() + 60
        while pub.get_subscription_count() < readers and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(2.0)   # discovery settled
        msg = PoseStamped()
        msg.header.frame_id = 'world'
        cpu, wall = [], []
        for _ in range(count):
            t0, w0 = time.thread_time(), time.perf_counter()
            pub.publish(msg)
            cpu.append(time.thread_time() - t0)
            wall.append(time.perf_counter() - w0)
            time.sleep(0.002)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
        for proc in procs:
            proc.kill()
            proc.wait()
    cpu.sort()
    wall.sort()
    return cpu[len(cpu) // 2] * 1e6, wall[len(wall) // 2] * 1e6, wall[int(0.9 * len(wall))] * 1e6


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--readers', default='1,4')
    parser.add_argument('--reliable', default='0,1')
    parser.add_argument('--count', type=int, default=1500)
    parser.add_argument('--role', choices=('reader',), help=argparse.SUPPRESS)
    parser.add_argument('--seconds', type=float, default=60.0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role:
        args.reliable = bool(int(args.reliable))
        reader(args)
        return 0
    env = child_env(free_domain_id(), tempfile.mkdtemp(prefix='wmr_publish_cost_'))
    os.environ.update({'ROS_DOMAIN_ID': env['ROS_DOMAIN_ID']})
    facts = machine()
    extra = {k: os.environ[k] for k in ('FASTDDS_BUILTIN_TRANSPORTS',
                                        'RMW_FASTRTPS_PUBLICATION_MODE') if k in os.environ}
    print(f"{facts['date']}, nproc {facts['nproc']}, load {facts['loadavg']}, "
          f"{extra or 'defaults'}")
    print('\n| readers | reliable | publish CPU p50 (us) | wall p50 / p90 (us) |')
    print('|---|---|---|---|')
    for n in (int(x) for x in args.readers.split(',')):
        for reliable in (bool(int(x)) for x in args.reliable.split(',')):
            cpu, wall, wall90 = publish_cost(n, reliable, args.count, env)
            print(f'| {n} | {reliable} | {cpu:.0f} | {wall:.0f} / {wall90:.0f} |', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
