"""
Pose sources a lab has (issue #13): message types, a mocap's topic, frame and clock offset.

One ``follower_team`` process hosts four followers configured by one parameter file:
``follower_1`` takes PoseStamped and warns above ``max_pose_age`` 30 ms, ``follower_2``
``nav_msgs/Odometry``, ``follower_3`` ``PoseWithCovarianceStamped``, ``follower_4`` reads
``vrpn_mocap``'s topic ``/vrpn_mocap/robot4/pose`` through a per-robot remap.
"""

import subprocess
import sys

from follower_driver import DEEP, FollowerDriver
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.qos import qos_profile_sensor_data
from ros_test_utils import params_files, ProbeNode, ROOT, stop_nodes
from trajectory_msgs.msg import MultiDOFJointTrajectory
from wmr_formation_ros.core.leader import Reference
from wmr_formation_ros.interface import contract
from wmr_formation_ros.interface.diagnostics import INDEX, WARN
from wmr_formation_ros.ros import qos
from wmr_formation_ros.ros.conversions import pose_to_msg, reference_to_msg
import yaml

# the real-time tier (issue #20): wall-clock DDS timing, `make test-realtime`
pytestmark = pytest.mark.realtime

ROBOTS = ['follower_1', 'follower_2', 'follower_3', 'follower_4']
MOCAP = '/vrpn_mocap/robot4/pose'
MS = 1_000_000
TYPES = {'follower_2': 'nav_msgs/msg/Odometry',
         'follower_3': 'geometry_msgs/msg/PoseWithCovarianceStamped'}


def _section(robot):
    params = {'formation': {'rho': 1.5, 'theta': 0.5}}
    if robot in TYPES:
        params['pose_type'] = TYPES[robot]
    if robot == 'follower_1':
        params['max_pose_age'] = 0.03
    return {'ros__parameters': params}


@pytest.fixture(scope='module')
def team(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('pose_sources')
    from conftest import make_ros_env, release_domain
    env = make_ros_env(tmp / 'ros_log')
    config = tmp / 'sources.yaml'
    config.write_text(yaml.safe_dump({f'/{r}/follower_controller': _section(r) for r in ROBOTS}))
    log = open(tmp / 'team.log', 'w')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'wmr_formation_ros.nodes.follower_team', *ROBOTS, '--ros-args',
         *params_files(None), '--params-file', str(config),
         '-r', f'/follower_4/pose:={MOCAP}'],   # this robot only, in a shared process
        env=env, stdout=log, stderr=subprocess.STDOUT, cwd=str(ROOT), start_new_session=True)
    proc.log_path, proc.log_file = tmp / 'team.log', log
    try:
        with ProbeNode(env) as probe:
            yield Sources(probe)
    finally:
        stop_nodes([proc])
        release_domain(env['ROS_DOMAIN_ID'])


class Sources:
    """The test's leader and pose sources, and what the followers answer."""

    def __init__(self, probe):
        self.probe, node = probe, probe.node
        # what each follower answers (this test publishes the poses of every type itself)
        self.followers = {r: FollowerDriver(probe, r, state_qos=DEEP,
                                            connect=False) for r in ROBOTS}
        self.rows = {r: d.states for r, d in self.followers.items()}
        self.diag = {r: d.diagnostics for r, d in self.followers.items()}
        self.ref_pub = node.create_publisher(MultiDOFJointTrajectory, contract.REFERENCE.name,
                                             qos.REFERENCE_PUB)
        sensor = qos_profile_sensor_data   # what vrpn_mocap offers by default (sensor_data_qos)
        self.pubs = {'follower_1': node.create_publisher(PoseStamped, '/follower_1/pose', 10),
                     'follower_2': node.create_publisher(Odometry, '/follower_2/pose', 10),
                     'follower_3': node.create_publisher(PoseWithCovarianceStamped,
                                                         '/follower_3/pose', 10),
                     'follower_4': node.create_publisher(PoseStamped, MOCAP, sensor)}
        probe.spin_until(lambda: all(p.get_subscription_count() for p in self.pubs.values())
                         and self.ref_pub.get_subscription_count() > 0, 40, 'the followers')
        self.k = 0

    def now(self):
        return self.probe.node.get_clock().now().nanoseconds

    def message(self, robot, stamp, frame='world', x=None):
        pose = np.array([-1.0 + 0.002 * self.k if x is None else x, 1.0, 0.1])
        msg = pose_to_msg(pose, stamp, frame)
        if robot == 'follower_2':
            out = Odometry(header=msg.header)
            out.pose.pose = msg.pose
            return out
        if robot == 'follower_3':
            out = PoseWithCovarianceStamped(header=msg.header)
            out.pose.pose = msg.pose
            return out
        return msg

    def run(self, seconds, offset_ns=0, frame='world', x=None):
        """Publish the reference and every pose at 50 Hz (``offset_ns``: follower_1 stamps)."""
        first = {r: len(v) for r, v in self.rows.items()}
        end = self.now() + int(seconds * 1e9)
        while self.now() < end:
            now = self.now()
            self.ref_pub.publish(reference_to_msg(Reference(0.0, np.array([0.5, 1.5, 0.1]),
                                                            np.zeros(3), np.zeros(3)),
                                                  now, 'world'))
            for r, pub in self.pubs.items():
                stamp = now + (offset_ns if r == 'follower_1' else 0)
                pub.publish(self.message(r, stamp, frame if r == 'follower_4' else 'world', x))
            self.k += 1
            self.probe.spin_for(0.02)
        return {r: np.array(v[first[r]:]) for r, v in self.rows.items()}


def _moves(rows):
    """Return whether the follower controlled (no fail-safe) and commanded a voltage."""
    last = rows[-5:]
    u = last[:, [INDEX['u_r'], INDEX['u_l']]]
    return len(rows) > 10 and not last[:, INDEX['failsafe']].any() and np.abs(u).max() > 1e-3


def _values(status):
    return {kv.key: kv.value for kv in status.values}


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_every_pose_type_and_the_remapped_mocap_topic_drive_their_follower(team):
    rows = team.run(2.0)
    for r in ROBOTS:
        assert _moves(rows[r]), r
    # the same validation and fail-safe for every type: a lost mocap body (NaN)
    rows = team.run(0.3, x=float('nan'))
    for r in ROBOTS:
        assert rows[r][-1][INDEX['failsafe']] == 1.0, r
    assert all(_moves(v) for v in team.run(1.0).values())


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_a_mocap_frame_that_is_not_world_frame_is_explained(team):
    team.run(0.5)
    first = len(team.diag['follower_4'])
    rows = team.run(1.5, frame='mocap')['follower_4']
    assert rows[-1][INDEX['failsafe']] == 1.0
    messages = [s.message for s in team.diag['follower_4'][first:]]
    explained = [m for m in messages if "pose frame 'mocap' is not 'world'" in m]
    assert explained, messages
    assert 'world_frame:=mocap' in explained[-1]   # what to do about it
    # 1.5 s of fail-safe is longer than resume_window (1 s, issue #19): disarmed, it
    # moves again only once armed (back in the world frame)
    assert not _moves(team.run(0.5)['follower_4'])
    follower = team.followers['follower_4']
    assert follower.trigger(follower.arm_client).success
    assert _moves(team.run(1.0)['follower_4'])


@pytest.mark.ros
@pytest.mark.timeout(120)
@pytest.mark.parametrize('offset_ms', [+100, -100])
def test_pose_age_reports_a_clock_offset_and_the_follower_keeps_controlling(team, offset_ms):
    first = len(team.diag['follower_1'])
    others_first = len(team.diag['follower_2'])
    rows = team.run(2.6, offset_ns=offset_ms * MS)['follower_1']
    assert _moves(rows)   # within max_future_stamp / reference_timeout: still controlled
    # the newest periodic report while the shifted stream ran (the window is 1 s)
    status = team.diag['follower_1'][first:][-1]
    values = _values(status)
    p50, worst = float(values['pose_age_p50_ms']), float(values['pose_age_max_ms'])
    # age = node clock - stamp: stamps 100 ms ahead give -100 ms plus the latency, which
    # follower_2 (unshifted, same publisher, same moments) measures alone: the difference
    # is the offset, whatever the latency on a loaded machine (100 ms >> max_pose_age 30)
    others = _values(team.diag['follower_2'][others_first:][-1])
    latency = float(others['pose_age_p50_ms'])
    assert p50 - latency == pytest.approx(-offset_ms, abs=20), (values, others)
    assert worst >= p50
    assert status.level == bytes([WARN]) and 'max_pose_age' in status.message
