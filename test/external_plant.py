"""
A lab's robots as the tests see them: an external pose source and motor driver process.

Not the package's ``plant_simulator``: its own rclpy node, clock, QoS choices, message
building and record.  Per robot it publishes ``/<robot>/pose`` (``--pose-topic``;
PoseStamped, by default *reliable* as ``vrpn_mocap`` does) stamped with its own wall
clock at ``--rate`` Hz and applies the newest ``/<robot>/wheel_voltages``
(``--voltage-topic``) with a zero-order hold (braking after ``--command-timeout``
without a command, as docs/hardware.md asks of a driver).  The robots' motion comes
from the core's rigid-body model (:class:`core.plant.TeamPlant`, the mathematics only)
started at the scenario's initial poses.

The clock starts when the first leader reference arrives (the robots stand still and
the mocap starts once the leader is up).  Options disturb the pose stream as best-effort
transport and mocap systems do: ``--repeat`` / ``--swap`` (fractions of poses sent twice,
or exchanged with the next one), ``--stamp-offset`` (s added to every stamp: a clock
offset between machines).  On SIGINT/SIGTERM, or after ``--duration`` s, it writes
``--out`` (npz): stamps, the true poses it published, the references it received and
the voltages it applied, then exits 0.

Usage: ``python test/external_plant.py --out plant.npz [--scenario 1] [--params-file F]`` with
``ROS_DOMAIN_ID`` etc. in the environment.
"""

import argparse
import signal
import sys
import time

from geometry_msgs.msg import PoseStamped
import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from wmr_formation_ros.core.model import RobotParameters
from wmr_formation_ros.core.plant import PlantOptions, TeamPlant
from wmr_formation_ros.core.simulation import Scenario


def _yaw(q):
    return float(np.arctan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z)))


def leader_at(references, stamps_ns):
    """
    Leader position at each stamp: newest reference not after it, extrapolated.

    ``references``: rows ``(stamp_ns, x, y, vx, vy, ax, ay)``; returns (K, 2), NaN
    before the first reference.  Written here again (not imported) on purpose: the
    tests compare the package's bag metrics with this independent computation.
    """
    refs = np.asarray(sorted(map(tuple, references)), dtype=float).reshape(-1, 7)
    out = np.full((len(stamps_ns), 2), np.nan)
    for k, stamp in enumerate(stamps_ns):
        older = np.nonzero(refs[:, 0] <= stamp)[0]
        if older.size == 0:
            continue
        r = refs[older[-1]]
        h = (stamp - r[0]) * 1e-9
        out[k] = r[1:3] + h * r[3:5] + 0.5 * h * h * r[5:7]
    return out


def formation_error(poses, rho, theta, leader):
    """``e = (x + rho cos(phi + theta), y + rho sin(phi + theta)) - leader``, (K, N, 2)."""
    psi = poses[..., 2] + theta
    z = np.stack([poses[..., 0] + rho * np.cos(psi), poses[..., 1] + rho * np.sin(psi)],
                 axis=-1)
    return z - leader[:, None, :]


class ExternalPlant:
    """The rclpy side: poses out, voltages in, references recorded."""

    def __init__(self, args):
        scenario = Scenario.load(args.scenario, extra=args.params_file)
        self.robots = list(scenario.robots)
        params = scenario.simulator_params()

        def plant():
            return TeamPlant(RobotParameters.from_params(params),
                             PlantOptions.from_params(params), scenario.initial_poses(),
                             params['voltage_limit'])
        plant().advance(np.zeros((len(self.robots), 2)), 0.02)   # load the kernel now
        self.plant = plant()
        self.args = args
        self.rng = np.random.default_rng(args.seed)
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('external_plant', context=self.context)
        pose_qos = QoSProfile(depth=10, reliability=(
            ReliabilityPolicy.BEST_EFFORT if args.best_effort else ReliabilityPolicy.RELIABLE))
        self.pose_pubs = [self.node.create_publisher(
            PoseStamped, args.pose_topic.format(robot=r), pose_qos) for r in self.robots]
        n = len(self.robots)
        self.u = np.zeros((n, 2))
        self.last_command = [None] * n
        for i, robot in enumerate(self.robots):
            self.node.create_subscription(
                Float64MultiArray, args.voltage_topic.format(robot=robot),
                lambda msg, i=i: self._on_voltages(i, msg), 10)
        self.node.create_subscription(
            MultiDOFJointTrajectory, '/leader/reference', self._on_reference,
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.references, self.stamps, self.poses, self.applied = [], [], [], []
        self.moving = [False] * n   # a robot has had a non-zero command
        self.zero_ns = []           # (robot index, node clock) of [0, 0] commands after that
        self.held = None         # a pose message kept back to be sent after the next one
        self.t0 = self.last = None
        self.node.create_timer(1.0 / args.rate, self._tick)

    def _on_voltages(self, i, msg):
        data = np.asarray(msg.data, dtype=float)
        if data.shape != (2,) or not np.all(np.isfinite(data)):
            self.u[i] = 0.0
            return
        self.u[i] = data
        self.last_command[i] = time.monotonic()
        if np.any(data):
            self.moving[i] = True
        elif self.moving[i]:
            self.zero_ns.append((i, self.node.get_clock().now().nanoseconds))

    def _on_reference(self, msg):
        point = msg.points[0]
        tr, vel, acc = point.transforms[0], point.velocities[0], point.accelerations[0]
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.references.append((stamp, tr.translation.x, tr.translation.y, vel.linear.x,
                                vel.linear.y, acc.linear.x, acc.linear.y))

    def _message(self, i, stamp_ns):
        p = self.plant.p[i]
        msg = PoseStamped()
        msg.header.frame_id = self.args.frame
        stamp_ns += int(round(self.args.stamp_offset * 1e9))
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.pose.position.x, msg.pose.position.y = float(p[0]), float(p[1])
        msg.pose.orientation.z = float(np.sin(0.5 * p[2]))
        msg.pose.orientation.w = float(np.cos(0.5 * p[2]))
        return msg

    def _tick(self):
        if not self.references:
            return   # robots wait until the leader is up
        now = time.monotonic()
        if self.t0 is None:
            self.t0 = self.last = now
        else:
            for i, last in enumerate(self.last_command):
                if last is not None and now - last > self.args.command_timeout:
                    self.u[i] = 0.0   # the driver's command watchdog
            self.applied.append(self.plant.advance(self.u, now - self.last))
            self.last = now
        stamp = self.node.get_clock().now().nanoseconds
        self.stamps.append(stamp)
        self.poses.append(self.plant.p.copy())
        msgs = [self._message(i, stamp) for i in range(len(self.robots))]
        self._send(msgs)
        if self.args.duration and now - self.t0 >= self.args.duration:
            raise SystemExit(0)

    def _send(self, msgs):
        """Publish one pose per robot, repeating or reordering some of them."""
        if self.held is not None:   # a swap: the newer pose went first, now the older one
            newer, older = msgs, self.held
            self.held = None
            for pub, a, b in zip(self.pose_pubs, newer, older):
                pub.publish(a)
                pub.publish(b)
            return
        draw = self.rng.random()
        if draw < self.args.swap:
            self.held = msgs
            return
        for pub, msg in zip(self.pose_pubs, msgs):
            pub.publish(msg)
            if draw < self.args.swap + self.args.repeat:
                pub.publish(msg)

    def save(self):
        """Write the record (npz)."""
        np.savez(self.args.out, robots=np.array(self.robots),
                 stamps_ns=np.array(self.stamps, dtype=np.int64),
                 poses=np.array(self.poses).reshape(-1, len(self.robots), 3),
                 references=np.array(self.references, dtype=float).reshape(-1, 7),
                 applied=np.array(self.applied).reshape(-1, len(self.robots), 2),
                 zero_ns=np.array(self.zero_ns, dtype=np.int64).reshape(-1, 2))


def main(argv=None):
    """Run the external plant until SIGINT/SIGTERM or ``--duration``."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--out', required=True)
    parser.add_argument('--scenario', default='1')
    parser.add_argument('--params-file', action='append', default=[])
    parser.add_argument('--rate', type=float, default=50.0)
    parser.add_argument('--duration', type=float, default=0.0)
    parser.add_argument('--frame', default='world')
    parser.add_argument('--best-effort', action='store_true')
    parser.add_argument('--repeat', type=float, default=0.0)
    parser.add_argument('--swap', type=float, default=0.0)
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--stamp-offset', type=float, default=0.0)
    parser.add_argument('--command-timeout', type=float, default=0.2)
    # a lab's own topic names ({robot}: the robot's name), e.g. /mocap/{robot}/pose
    parser.add_argument('--pose-topic', default='/{robot}/pose')
    parser.add_argument('--voltage-topic', default='/{robot}/wheel_voltages')
    args = parser.parse_args(argv)
    plant = ExternalPlant(args)
    executor = SingleThreadedExecutor(context=plant.context)
    executor.add_node(plant.node)

    def stop(_signum, _frame):
        raise SystemExit(0)

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    try:
        executor.spin()
    except (SystemExit, KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        plant.save()
        executor.shutdown()
        plant.node.destroy_node()
        rclpy.try_shutdown(context=plant.context)
    return 0


if __name__ == '__main__':
    sys.exit(main())
