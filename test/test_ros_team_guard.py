"""
Issue #19: the team_guard process over DDS -- the team stop latch and what sets it.

One guard process watches three robots (r3's pose remapped to ``/mocap/r3/pose``) whose
poses and commands the test publishes at 50 Hz (a mocap and three healthy followers);
the test reads ``/team/estop`` with the
reliable, transient-local request every follower makes, ``/diagnostics``, and calls
``/team/stop`` and ``/team/release``.  The measured times from the first offending
pose (or the last command, the last heartbeat) to ``/team/estop`` true are written to
``latency.json`` in the test's temporary directory and printed.
"""

import json
import math
import time

from conftest import make_ros_env, release_domain
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
import pytest
from ros_test_utils import output_of, ProbeNode, start_node, stop_nodes
from std_msgs.msg import Bool, Empty, Float64MultiArray
from std_srvs.srv import Trigger

from wmr_formation_ros.interface import contract
from wmr_formation_ros.interface.diagnostics import ERROR, OK, WARN
from wmr_formation_ros.ros import qos
from wmr_formation_ros.ros.conversions import ns_to_time

# the real-time tier (issue #20): wall-clock DDS timing, `make test-realtime`
pytestmark = pytest.mark.realtime

ROBOTS = ('r1', 'r2', 'r3')
HOME = {'r1': (-1.0, 0.0), 'r2': (0.0, 0.0), 'r3': (1.0, 0.0)}
MIN_DISTANCE = 0.4
COMMAND_TIMEOUT = 1.0
HEARTBEAT_TIMEOUT = 1.0
PERIOD = 0.02
SPEED = 1.0           # m/s of the scripted motions (max_speed is 2 m/s: no jump)
GUARD_ARGS = ['-p', f'robots:=[{",".join(ROBOTS)}]', '-p', 'arena.x:=[-2.0, 2.0]',
              '-p', 'arena.y:=[-1.5, 1.5]', '-p', 'guard.arena_margin:=0.1',
              '-p', f'guard.min_distance:={MIN_DISTANCE}', '-p', 'guard.max_speed:=2.0',
              '-p', 'guard.jump_tolerance:=0.1', '-p', 'guard.max_z:=0.3',
              '-p', 'guard.max_tilt:=0.35', '-p', 'guard.pose_timeout:=2.0',
              '-p', f'guard.command_timeout:={COMMAND_TIMEOUT}',
              '-p', f'heartbeat_timeout:={HEARTBEAT_TIMEOUT}',
              '-r', '/r3/pose:=/mocap/r3/pose']   # a lab's remap of one pose (absolute names)
POSE_TOPICS = {'r1': '/r1/pose', 'r2': '/r2/pose', 'r3': '/mocap/r3/pose'}


class Team:
    """The test side: a mocap, three followers, an operator, and the stop's readers."""

    def __init__(self, probe):
        node = probe.node
        self.probe = probe
        self.places = dict(HOME)
        self.targets = dict(HOME)
        self.z = dict.fromkeys(ROBOTS, 0.0)
        self.q = {r: (0.0, 0.0, 0.0, 1.0) for r in ROBOTS}
        self.commanding = set(ROBOTS)
        self.heartbeat = True
        self.publishing = False
        self.watch = None          # predicate of the places: the first offending tick
        self.offended_at = None    # monotonic time of the first offending publish
        self.last_command = {}
        self.last_heartbeat = None
        self.estop = []            # (monotonic receipt, data)
        self.status = []           # team_guard DiagnosticStatus, in arrival order
        self.ticks = 0
        self.pose_pubs = {r: node.create_publisher(PoseStamped, POSE_TOPICS[r], qos.POSE)
                          for r in ROBOTS}
        self.cmd_pubs = {r: node.create_publisher(Float64MultiArray, f'/{r}/wheel_voltages',
                                                  qos.VOLTAGES) for r in ROBOTS}
        self.heartbeat_pub = node.create_publisher(Empty, contract.TEAM_HEARTBEAT.name,
                                                   qos.of(contract.TEAM_HEARTBEAT))
        self.estop_sub = node.create_subscription(
            Bool, contract.TEAM_ESTOP.name,
            lambda m: self.estop.append((time.monotonic(), m.data)),
            qos.requested(contract.TEAM_ESTOP))
        node.create_subscription(
            DiagnosticArray, contract.DIAGNOSTICS.name,
            lambda m: self.status.extend(s for s in m.status if s.name == 'team_guard'),
            qos.DIAGNOSTICS)
        self.stop_client = node.create_client(Trigger, contract.TEAM_STOP_SERVICE)
        self.release_client = node.create_client(Trigger, contract.TEAM_RELEASE_SERVICE)
        node.create_timer(PERIOD, self._tick)
        probe.spin_until(lambda: all(p.get_subscription_count() > 0
                                     for p in self.pose_pubs.values())
                         and all(p.get_subscription_count() > 0
                                 for p in self.cmd_pubs.values())
                         and self.heartbeat_pub.get_subscription_count() > 0
                         and self.estop, 30, 'the guard to connect')

    def _tick(self):
        if not self.publishing:
            return
        self.ticks += 1
        stamp = time.time_ns()
        for robot in ROBOTS:
            (x, y), (tx, ty) = self.places[robot], self.targets[robot]
            gap = math.hypot(tx - x, ty - y)
            k = 1.0 if gap <= SPEED * PERIOD else SPEED * PERIOD / gap
            self.places[robot] = (x + k * (tx - x), y + k * (ty - y))
        if self.watch is not None and self.offended_at is None and self.watch(self):
            self.offended_at = time.monotonic()
        for robot in ROBOTS:
            msg = PoseStamped()
            msg.header.stamp = ns_to_time(stamp)
            msg.header.frame_id = 'world'
            p, q = msg.pose.position, msg.pose.orientation
            (p.x, p.y), p.z = self.places[robot], self.z[robot]
            q.x, q.y, q.z, q.w = self.q[robot]
            self.pose_pubs[robot].publish(msg)
        for robot in self.commanding:
            self.cmd_pubs[robot].publish(Float64MultiArray(data=[0.0, 0.0]))
            self.last_command[robot] = time.monotonic()
        if self.heartbeat and self.ticks % 5 == 0:
            self.heartbeat_pub.publish(Empty())
            self.last_heartbeat = time.monotonic()

    # -- helpers ------------------------------------------------------------
    def stopped(self):
        """Return the newest value on /team/estop."""
        return self.estop[-1][1]

    def call(self, client):
        return self.probe.call(client, Trigger.Request(), timeout=10.0, resend=1.0)

    def restore(self):
        """Every robot home, level, commanding, heartbeat on; released."""
        self.targets = dict(HOME)
        self.z = dict.fromkeys(ROBOTS, 0.0)
        self.q = {r: (0.0, 0.0, 0.0, 1.0) for r in ROBOTS}
        self.commanding, self.heartbeat, self.publishing = set(ROBOTS), True, True
        self.watch, self.offended_at = None, None
        self.probe.spin_until(lambda: self.places == self.targets, 20, 'the robots home')
        self.probe.spin_for(0.2)
        answer = self.call(self.release_client)
        assert answer.success, answer.message
        self.probe.spin_until(lambda: not self.stopped(), 5, '/team/estop false')

    def offend(self, watch, what):
        """Wait for /team/estop true after ``watch`` held; return the latency (s)."""
        self.watch, self.offended_at = watch, None
        count = len(self.estop)
        self.probe.spin_until(lambda: len(self.estop) > count and self.stopped(), 10,
                              f'/team/estop true ({what})')
        assert self.offended_at is not None, what
        return self.estop[-1][0] - self.offended_at

    def wait_status(self, predicate, what):
        """Spin until the newest team_guard status satisfies ``predicate``; return it."""
        self.probe.spin_until(lambda: self.status and predicate(self.status[-1]), 5,
                              f'team_guard diagnostics: {what}')
        return self.status[-1]

    def stop_status(self):
        """Return the newest status once it says stopped."""
        return self.wait_status(lambda s: values(s)['state'] == 'stopped', 'stopped')


def values(status):
    return {kv.key: kv.value for kv in status.values}


@pytest.fixture(scope='module')
def team(tmp_path_factory):
    """Start a team_guard process for three robots; connect the test side."""
    tmp = tmp_path_factory.mktemp('team_guard')
    env = make_ros_env(tmp / 'ros_log')
    proc = start_node('team_guard', GUARD_ARGS, env, tmp)
    latency = {}
    try:
        with ProbeNode(env) as probe:
            yield proc, Team(probe), latency
        assert proc.poll() is None, output_of(proc)
    finally:
        stop_nodes([proc])
        release_domain(env['ROS_DOMAIN_ID'])
        (tmp / 'latency.json').write_text(json.dumps(latency, indent=1))
        print('\nteam_guard: offending input -> /team/estop true (s):',
              json.dumps(latency))


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_starts_stopped_and_releases_once_the_geometry_is_fine(team):
    proc, t, _ = team
    assert t.estop[0][1] is True
    status = t.stop_status()
    assert status.level == bytes([WARN])
    early = t.call(t.release_client)    # no pose yet: the guard cannot check the geometry
    assert not early.success and 'no pose of r1 yet' in early.message
    assert 'no pose of r3 yet on /mocap/r3/pose' in early.message   # the remapped name
    assert t.stopped()
    t.restore()
    status = t.wait_status(lambda s: values(s)['state'] == 'released', 'released')
    assert status.level == bytes([OK])
    assert 'team released' in output_of(proc)


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_two_robots_too_close_stop_the_team_and_release_waits_until_they_part(team):
    proc, t, latency = team
    t.restore()
    t.targets['r2'] = (-0.7, 0.0)      # towards r1 at 1 m/s, to 0.3 m
    latency['distance'] = t.offend(
        lambda s: math.dist(s.places['r1'], s.places['r2']) < MIN_DISTANCE, 'distance')
    status = t.stop_status()
    assert status.level == bytes([ERROR]), status
    assert 'r1 and r2' in values(status)['reason'] and 'r1 and r2' in values(status)['violations']
    refused = t.call(t.release_client)
    assert not refused.success and 'r1 and r2 are' in refused.message
    assert t.stopped()
    t.restore()                         # apart again: released
    log = output_of(proc)
    assert log.count('team stop: r1 and r2 are') == 1   # logged once


@pytest.mark.ros
@pytest.mark.timeout(60)
@pytest.mark.parametrize('case', ['arena', 'jump', 'tilt', 'height'])
def test_outside_the_arena_a_jump_and_a_tilted_pose_stop_the_team(team, case):
    _proc, t, latency = team
    t.restore()
    if case == 'arena':
        t.targets['r3'] = (2.3, 0.0)
        watch = lambda s: s.places['r3'][0] > 2.1   # noqa: E731
    elif case == 'jump':
        t.places['r1'] = t.targets['r1'] = (-1.0, 1.0)   # 1 m in one period: a swapped body
        watch = lambda s: True   # noqa: E731
    elif case == 'tilt':
        t.q['r2'] = (math.sin(0.25), 0.0, 0.0, math.cos(0.25))   # roll 0.5 rad
        watch = lambda s: True   # noqa: E731
    else:
        t.z['r2'] = 0.5
        watch = lambda s: True   # noqa: E731
    latency[case] = t.offend(watch, case)
    reason = values(t.stop_status())['reason']
    assert {'arena': 'r3 outside the arena', 'jump': 'pose jump of r1',
            'tilt': 'r2 tilted', 'height': 'r2 at z ='}[case] in reason
    answer = t.call(t.release_client)
    if case == 'jump':   # an event: the poses are consistent again, the operator may release
        assert answer.success, answer.message
    else:                # the condition persists: refused, naming it
        assert not answer.success
        assert {'arena': 'outside the arena', 'tilt': 'tilted', 'height': 'z ='}[case] \
            in answer.message
        assert t.stopped()
    t.restore()


def _stops_after_a_time_out(t, last, timeout, latency, label, reason, refusal):
    """Check the team stops, not before ``timeout`` after ``last()``, and refuses release."""
    count = len(t.estop)
    t.probe.spin_until(lambda: len(t.estop) > count and t.stopped(), 10, 'the stop')
    waited = t.estop[-1][0] - last()
    latency[label] = waited
    assert waited >= timeout     # not before the time-out
    assert reason in values(t.stop_status())['reason']
    refused = t.call(t.release_client)
    assert not refused.success and refusal in refused.message
    t.restore()


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_a_silent_follower_stops_the_team_naming_it(team):
    _proc, t, latency = team
    t.restore()
    t.commanding.discard('r2')         # r2's follower crashed
    _stops_after_a_time_out(t, lambda: t.last_command['r2'], COMMAND_TIMEOUT, latency,
                            'silent (after the last command)', 'follower r2 silent', 'r2')


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_a_lost_operator_heartbeat_stops_the_team(team):
    _proc, t, latency = team
    t.restore()
    t.heartbeat = False
    _stops_after_a_time_out(t, lambda: t.last_heartbeat, HEARTBEAT_TIMEOUT, latency,
                            'heartbeat (after the last one)', 'operator heartbeat lost',
                            'heartbeat')


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_a_stop_by_request_is_latched_for_a_subscriber_that_joins_later(team):
    _proc, t, _ = team
    t.restore()
    answer = t.call(t.stop_client)
    assert answer.success and 'stopped by /team/stop' in answer.message
    t.probe.spin_until(t.stopped, 5, '/team/estop true')
    late = []
    sub = t.probe.node.create_subscription(Bool, contract.TEAM_ESTOP.name,
                                           lambda m: late.append(m.data),
                                           qos.requested(contract.TEAM_ESTOP))
    t.probe.spin_until(lambda: late, 10, 'the latched stop')
    assert late == [True]
    assert t.stop_status().level == bytes([WARN])
    t.probe.node.destroy_subscription(sub)
    t.restore()


@pytest.mark.ros
@pytest.mark.timeout(30)
@pytest.mark.parametrize('bad, name', [('arena.x:=[2.0, -2.0]', 'arena.x'),
                                       ('guard.min_distance:=-1.0', 'guard.min_distance')])
def test_a_bad_parameter_ends_the_guard_at_start_naming_it(tmp_path, bad, name):
    env = make_ros_env(tmp_path / 'ros_log')
    proc = start_node('team_guard', GUARD_ARGS + ['-p', bad], env, tmp_path)
    try:
        assert proc.wait(20) == 2
    finally:
        stop_nodes([proc])
        release_domain(env['ROS_DOMAIN_ID'])
    assert name in proc.log_path.read_text()
