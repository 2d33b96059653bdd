"""
Transport floor: rclpy PoseStamped publish -> receive between two processes.

    .venv/bin/python benchmarks/transport_latency.py --duration 60 [--rate 50] \
        [--executor events|single]
    .venv/bin/python benchmarks/transport_latency.py --pingpong --duration 10

One-way mode: a sender process publishes a ``geometry_msgs/PoseStamped`` at
``--rate`` Hz with the sensor-data QoS of ``/<robot>/pose``, its stamp = the
CLOCK_MONOTONIC time just before ``publish``; a receiver process (the node
runtime's executor) takes ``now - stamp`` in its callback.  The first 2 s are
left out (discovery).  Ping-pong mode: the sender publishes the next pose as
soon as the echo (reliable, like ``wheel_voltages``) of the previous one came
back, which gives the round trip and the CPU per hop that a lockstep step is
made of.  Prints p50/p99/max and the CPU of both processes.
"""

import argparse
import json
import os
import subprocess
import sys
import time

from harness import child_env, cpu_seconds, free_domain_id, machine, percentile

SKIP_S = 2.0


def _node(name, executor):
    import rclpy
    from wmr_formation_ros.ros.runtime import make_executor
    rclpy.init()
    node = rclpy.create_node(name)
    ex = make_executor(kind=executor)
    ex.add_node(node)
    return rclpy, node, ex


def receiver(args):
    """Receive poses, record the one-way latency (or echo them back)."""
    from geometry_msgs.msg import PoseStamped
    from wmr_formation_ros.ros import qos
    rclpy, node, ex = _node('receiver', args.executor)
    lat = []
    start = time.monotonic_ns()
    echo = node.create_publisher(PoseStamped, 'echo', qos.VOLTAGES) if args.pingpong else None

    def on_pose(msg):
        if echo is not None:
            echo.publish(msg)
            return
        now = time.monotonic_ns()
        sent = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if sent - start > SKIP_S * 1e9:
            lat.append((now - sent) / 1e3)
    node.create_subscription(PoseStamped, 'pose', on_pose, qos.POSE)
    deadline = time.monotonic() + args.duration + 20
    while time.monotonic() < deadline and not os.path.exists(args.done):
        ex.spin_once(timeout_sec=0.05)
    with open(args.out, 'w') as stream:
        json.dump(lat, stream)
    node.destroy_node()
    rclpy.try_shutdown()


def sender(args):
    """Publish poses at ``rate`` (or ping-pong); return the round trips (us)."""
    from geometry_msgs.msg import PoseStamped
    from wmr_formation_ros.ros import qos
    rclpy, node, ex = _node('sender', args.executor)
    pub = node.create_publisher(PoseStamped, 'pose', qos.POSE)
    rtt, state = [], {'sent': None}

    def send():
        msg = PoseStamped()
        msg.header.frame_id = 'world'
        now = time.monotonic_ns()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, 1_000_000_000)
        state['sent'] = now
        pub.publish(msg)

    def on_echo(_msg):
        now = time.monotonic_ns()
        if now - t0 > SKIP_S * 1e9:
            rtt.append((now - state['sent']) / 1e3)
        send()
    while pub.get_subscription_count() == 0:
        ex.spin_once(timeout_sec=0.05)
    t0 = time.monotonic_ns()
    if args.pingpong:
        node.create_subscription(PoseStamped, 'echo', on_echo, qos.VOLTAGES)
        while node.count_publishers('echo') == 0:
            ex.spin_once(timeout_sec=0.05)
        time.sleep(0.5)
        send()
    else:
        node.create_timer(1.0 / args.rate, send)
    cpu0 = cpu_seconds(os.getpid())
    end = time.monotonic() + args.duration
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
        if args.pingpong and state['sent'] and time.monotonic_ns() - state['sent'] > 1e9:
            send()   # a lost best-effort pose: go on
    cpu = cpu_seconds(os.getpid()) - cpu0
    node.destroy_node()
    rclpy.try_shutdown()
    return rtt, cpu


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--duration', type=float, default=60.0)
    parser.add_argument('--rate', type=float, default=50.0)
    parser.add_argument('--executor', choices=('events', 'single'), default='events')
    parser.add_argument('--pingpong', action='store_true')
    parser.add_argument('--role', choices=('receiver',), help=argparse.SUPPRESS)
    parser.add_argument('--out', help=argparse.SUPPRESS)
    parser.add_argument('--done', help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == 'receiver':
        return receiver(args)
    tmp = f'/tmp/wmr_transport_{os.getpid()}'
    env = child_env(free_domain_id(), tmp + '_log')
    os.environ.update(env)
    cmd = [sys.executable, __file__, '--role', 'receiver', '--out', tmp + '.json',
           '--done', tmp + '.done', '--duration', str(args.duration),
           '--executor', args.executor] + (['--pingpong'] if args.pingpong else [])
    proc = subprocess.Popen(cmd, env=env)
    try:
        rtt, cpu_send = sender(args)
        recv_cpu = cpu_seconds(proc.pid)
        open(tmp + '.done', 'w').close()
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    facts = machine()
    print(f"{facts['date']}, nproc {facts['nproc']}, {facts['cpu']}, load {facts['loadavg']}, "
          f'executor {args.executor}')
    if args.pingpong:
        n = len(rtt)
        print(f'ping-pong PoseStamped (best effort) / echo (reliable), {n} round trips in '
              f'{args.duration} s: RTT p50 {percentile(rtt, 50):.0f} us, p99 '
              f'{percentile(rtt, 99):.0f} us, max {max(rtt):.0f} us; sender CPU '
              f'{cpu_send / max(n, 1) * 1e6:.0f} us per round trip; receiver CPU (incl. '
              f'start-up) {recv_cpu:.2f} s')
    else:
        with open(tmp + '.json') as stream:
            lat = json.load(stream)
        print(f'one-way PoseStamped at {args.rate} Hz, {len(lat)} samples after the first '
              f'{SKIP_S} s: p50 {percentile(lat, 50):.0f} us, p99 {percentile(lat, 99):.0f} '
              f'us, max {max(lat):.0f} us; sender CPU {cpu_send / args.duration * 100:.2f} %')
    for suffix in ('.json', '.done'):
        if os.path.exists(tmp + suffix):
            os.remove(tmp + suffix)
    return 0


if __name__ == '__main__':
    sys.exit(main())
