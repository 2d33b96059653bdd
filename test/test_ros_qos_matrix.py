"""
Every input topic matches what real publishers offer (issue #13, docs/hardware.md).

For each topic a node subscribes -- the leader reference and the poses (follower),
the wheel voltages (simulator), ``/clock`` (lockstep leader) -- publishers offering
{reliable, best effort} x {volatile, transient local} are created one after the
other, and the node must act on what each delivers; where a mode refuses one, the
refusal must be on ``/diagnostics``.  A publisher only counts a subscription it
matched, so ``get_subscription_count()`` is the DDS verdict; the node's reaction is
the proof of delivery.
"""

import itertools

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_test_utils import params_files, ProbeNode, start_node, stop_nodes
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from wmr_formation_ros.core.leader import build_leader
from wmr_formation_ros.core.simulation import Scenario
from wmr_formation_ros.interface import contract
from wmr_formation_ros.ros import qos
from wmr_formation_ros.ros.conversions import clock_msg, pose_to_msg, reference_to_msg

ROBOT = 'follower_1'
COMBOS = list(itertools.product((True, False), (False, True)))   # (reliable, latched)


def offered(reliable, latched):
    """Return a publisher's QoS: reliable or best effort, transient local or volatile."""
    return QoSProfile(depth=10, reliability=(ReliabilityPolicy.RELIABLE if reliable
                                             else ReliabilityPolicy.BEST_EFFORT),
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                  else DurabilityPolicy.VOLATILE))


def name(reliable, latched):
    return f'{"reliable" if reliable else "best effort"}, ' \
           f'{"transient local" if latched else "volatile"}'


class Driver:
    """Scripted leader and pose source for one real-time follower, stamped now."""

    def __init__(self, probe):
        self.probe, self.node = probe, probe.node
        self.answers = []
        self.node.create_subscription(Float64MultiArray, f'/{ROBOT}/wheel_voltages',
                                      lambda m: self.answers.append(list(m.data)),
                                      qos.VOLTAGES)
        scenario = Scenario.load(1)
        self.leader = build_leader(scenario.leader_params())
        self.start = scenario.initial_poses()[0]
        self.k = 0

    def now(self):
        return self.node.get_clock().now().nanoseconds

    def run(self, ref_pub, pose_pub, seconds):
        """Publish references (if ``ref_pub``) and poses at 50 Hz; return the answers."""
        first = len(self.answers)
        end = self.probe.node.get_clock().now().nanoseconds + int(seconds * 1e9)
        while self.now() < end:
            stamp = self.now()
            if ref_pub is not None:
                ref_pub.publish(reference_to_msg(self.leader.reference(0.0), stamp, 'world'))
            pose = self.start + np.array([0.001 * self.k, 0.0, 0.0])
            self.k += 1
            pose_pub.publish(pose_to_msg(pose, stamp, 'world'))
            self.probe.spin_for(0.02)
        return self.answers[first:]


def matched(probe, pub, what):
    probe.spin_until(lambda: pub.get_subscription_count() > 0, 20, what)


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_realtime_follower_takes_reference_and_poses_from_every_publisher(ros_env, tmp_path):
    follower = start_node('follower_controller', ['-r', f'__ns:=/{ROBOT}', *params_files(1)],
                          ros_env, tmp_path)
    try:
        with ProbeNode(ros_env) as probe:
            node, drive = probe.node, Driver(probe)
            pose_pub = node.create_publisher(PoseStamped, f'/{ROBOT}/pose', qos.POSE)
            matched(probe, pose_pub, 'the pose subscription')
            for combo in COMBOS:
                ref_pub = node.create_publisher(MultiDOFJointTrajectory,
                                                contract.REFERENCE.name, offered(*combo))
                matched(probe, ref_pub, f'a {name(*combo)} reference publisher')
                # no reference for longer than reference_timeout: zero voltages ...
                assert drive.run(None, pose_pub, 0.8)[-1] == [0.0, 0.0], name(*combo)
                # ... until this publisher's references arrive: the follower moves
                answers = drive.run(ref_pub, pose_pub, 1.0)
                assert answers and any(a != [0.0, 0.0] for a in answers[-10:]), name(*combo)
                node.destroy_publisher(ref_pub)
            ref_pub = node.create_publisher(MultiDOFJointTrajectory, contract.REFERENCE.name,
                                            qos.REFERENCE_PUB)
            node.destroy_publisher(pose_pub)
            for combo in COMBOS:
                pose_pub = node.create_publisher(PoseStamped, f'/{ROBOT}/pose', offered(*combo))
                matched(probe, pose_pub, f'a {name(*combo)} pose publisher')
                answers = drive.run(ref_pub, pose_pub, 0.6)   # one answer per pose
                assert len(answers) >= 10 and answers[-1] != [0.0, 0.0], name(*combo)
                node.destroy_publisher(pose_pub)
    finally:
        stop_nodes([follower])
    assert 'incompatible' not in follower.log_path.read_text()


def diagnostics_of(probe, status_name):
    """Collect the ``/diagnostics`` statuses named ``status_name`` (a list)."""
    got = []
    probe.node.create_subscription(
        DiagnosticArray, contract.DIAGNOSTICS.name,
        lambda m: got.extend(s for s in m.status if s.name == status_name), 50)
    return got


@pytest.mark.ros
@pytest.mark.timeout(90)
def test_lockstep_follower_reports_the_reference_publishers_it_refuses(ros_env, tmp_path):
    follower = start_node('follower_controller', ['-r', f'__ns:=/{ROBOT}', *params_files(1),
                                                  '-p', 'lockstep:=true'], ros_env, tmp_path)
    try:
        with ProbeNode(ros_env) as probe:
            node = probe.node
            reports = diagnostics_of(probe, f'{ROBOT}/follower_controller: QoS')
            pubs = []
            for combo, policy in (((True, False), 'DURABILITY'),
                                  ((False, True), 'RELIABILITY')):
                pubs.append(node.create_publisher(MultiDOFJointTrajectory,
                                                  contract.REFERENCE.name, offered(*combo)))
                probe.spin_until(lambda: any(policy in s.message for s in reports), 30,
                                 f'the refusal of a {name(*combo)} reference')
                assert pubs[-1].get_subscription_count() == 0
            latched = node.create_publisher(MultiDOFJointTrajectory, contract.REFERENCE.name,
                                            offered(True, True))
            matched(probe, latched, 'the latched reference publisher')
    finally:
        stop_nodes([follower])
    log = follower.log_path.read_text()
    assert 'lockstep' in log and 'refused' in log and 'transient local' in log, log
    assert reports[-1].level == bytes([2]) and reports[-1].hardware_id == ROBOT


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_simulator_takes_voltages_from_every_publisher(ros_env, tmp_path):
    sim = start_node('plant_simulator', [*params_files(1), '-p', f'robots:=[{ROBOT}]'],
                     ros_env, tmp_path)
    try:
        with ProbeNode(ros_env) as probe:
            node = probe.node
            speed = []
            node.create_subscription(Odometry, f'/{ROBOT}/ground_truth',
                                     lambda m: speed.append(m.twist.twist.linear.x),
                                     qos.GROUND_TRUTH)
            probe.spin_until(lambda: speed, 30, 'the ground truth')
            for k, combo in enumerate(COMBOS):
                sign = 1.0 if k % 2 == 0 else -1.0
                pub = node.create_publisher(Float64MultiArray, f'/{ROBOT}/wheel_voltages',
                                            offered(*combo))
                matched(probe, pub, f'a {name(*combo)} voltage publisher')
                end = len(speed)
                for _ in range(40):   # 0.8 s of commands, driving forward or backward
                    pub.publish(Float64MultiArray(data=[6.0 * sign, 6.0 * sign]))
                    probe.spin_for(0.02)
                assert sign * speed[-1] > 0.05 and len(speed) > end, name(*combo)
                node.destroy_publisher(pub)
    finally:
        stop_nodes([sim])


@pytest.mark.ros
@pytest.mark.timeout(90)
def test_lockstep_leader_takes_a_latched_clock_and_reports_the_others(ros_env, tmp_path):
    leader = start_node('virtual_leader', [*params_files(1), '-p', 'lockstep:=true',
                                           '-p', 'use_sim_time:=true'], ros_env, tmp_path)
    try:
        with ProbeNode(ros_env) as probe:
            node = probe.node
            refs = []
            node.create_subscription(MultiDOFJointTrajectory, contract.REFERENCE.name,
                                     lambda m: refs.append(m.header.stamp.sec), qos.REFERENCE_SUB)
            reports = diagnostics_of(probe, 'virtual_leader: QoS')
            pub = node.create_publisher(ClockMsg, contract.CLOCK.name, offered(True, True))
            matched(probe, pub, 'a latched /clock publisher')
            probe.spin_until(lambda: pub.publish(clock_msg(10 * 10**9)) or 10 in refs, 20,
                             'a reference at t=10 s')
            node.destroy_publisher(pub)
            for combo, policy in (((True, False), 'DURABILITY'),
                                  ((False, False), 'RELIABILITY')):
                refused = node.create_publisher(ClockMsg, contract.CLOCK.name, offered(*combo))
                probe.spin_until(lambda: any(policy in s.message for s in reports), 30,
                                 f'the refusal of a {name(*combo)} /clock')
                assert refused.get_subscription_count() == 0
    finally:
        stop_nodes([leader])
