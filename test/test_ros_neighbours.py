"""
A follower's neighbours over DDS (issue #22): bad neighbour input makes it fail safe, named.

One ``follower_controller`` process with the safety filter on and one neighbour
(``safety.neighbours: [follower_2]``, whose pose a remap moved to a mocap topic, as
``wmr-formation run --remap`` gives it), driven step by step by the test: it publishes
the leader reference, follower_1's pose and follower_2's pose.  The follower waits for its
neighbour before it controls; a neighbour pose in another frame, with NaN or stale (older
than ``pose_timeout`` at the own pose) next to it makes it answer with zero voltages and
report ``failsafe: neighbour follower_2 ...`` on ``/diagnostics``; good poses again and it
resumes; the rejections are counted there.
"""

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
import numpy as np
import pytest
from ros_test_utils import (assert_invalid_configurations, connect_follower, output_of,
                            params_files, ProbeNode, start_node, stop_nodes)
from std_msgs.msg import Float64MultiArray

from wmr_formation_ros.core.leader import build_leader
from wmr_formation_ros.core.simulation import Scenario
from wmr_formation_ros.core.timing import to_s
from wmr_formation_ros.ros import qos
from wmr_formation_ros.ros.conversions import pose_to_msg, reference_to_msg

ROBOT, NEIGHBOUR = 'follower_1', 'follower_2'
MOCAP = '/vrpn_mocap/robot2/pose'   # where follower_2's pose is published (remapped)
STATUS = f'{ROBOT}/follower_controller'
T0_NS = 1_000_000_000
STEP_NS = 20_000_000
TIMEOUT = 2.0   # s, pose_timeout (and reference_timeout): pauses of the test are no time-out


class Harness:
    """Publishes the reference and both poses; collects the answers and the diagnostics."""

    def __init__(self, probe):
        self.probe = probe
        node = probe.node
        self.received, self.statuses = [], []
        node.create_subscription(Float64MultiArray, f'/{ROBOT}/wheel_voltages',
                                 lambda m: self.received.append(np.array(m.data)), qos.VOLTAGES)
        node.create_subscription(DiagnosticArray, '/diagnostics', self._diagnostics, 100)
        self.ref_pub, self.pose_pub = connect_follower(probe, ROBOT, 'wheel_voltages')
        self.nb_pub = node.create_publisher(PoseStamped, MOCAP, qos.POSE)
        probe.spin_until(lambda: self.nb_pub.get_subscription_count() > 0, 30,
                         'the follower to subscribe its neighbour')
        probe.spin_for(0.5)
        self.leader = build_leader(Scenario.load(1).leader_params())
        self.stamp = T0_NS

    def _diagnostics(self, msg):
        for status in msg.status:
            if status.name == STATUS:
                self.statuses.append((status.message,
                                      {kv.key: kv.value for kv in status.values}))

    def own_pose(self, stamp):
        k = (stamp - T0_NS) / STEP_NS
        return np.array([-4.0 + 0.03 * k, 2.0 - 0.01 * k, 0.02 * k])

    def step(self, neighbour='good', advance_ns=STEP_NS):
        """One step: the neighbour's pose (``good``, ``frame``, ``nan``, None), ref, pose."""
        self.stamp += advance_ns
        own = self.own_pose(self.stamp)
        if neighbour is not None:
            where = own + np.array([1.0, 0.6, 0.0])   # 1.17 m away: within safety.range
            if neighbour == 'nan':
                where[0] = np.nan
            frame = 'odom' if neighbour == 'frame' else 'world'
            self.nb_pub.publish(pose_to_msg(where, self.stamp, frame))
        ref_stamp = self.stamp - 5_000_000
        self.ref_pub.publish(reference_to_msg(self.leader.reference(to_s(ref_stamp)),
                                              ref_stamp, 'world'))
        self.probe.spin_for(0.05)   # the neighbour pose and the reference first
        count = len(self.received)
        for _ in range(5):   # re-sent if best effort lost it
            self.pose_pub.publish(pose_to_msg(own, self.stamp, 'world'))
            try:
                self.probe.spin_until(lambda: len(self.received) > count, 1.0, 'voltages')
                break
            except AssertionError:
                continue
        assert len(self.received) == count + 1, 'no single answer to a pose'
        return self.received[-1]

    def reported(self, *words):
        """Whether a status message of the follower holds all ``words`` (within 3 s)."""
        def seen():
            return any(all(w in message for w in words) for message, _v in self.statuses)
        try:   # at once on a change of state, else with the next 1 Hz report
            self.probe.spin_until(seen, 3.0, f'a status with {words}')
        except AssertionError:
            return False
        return True


def _controls(u):
    return np.all(np.isfinite(u)) and np.abs(u).max() > 0.0


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_bad_neighbour_input_makes_the_follower_fail_safe_naming_it(ros_env, tmp_path):
    proc = start_node('follower_controller', [
        '-r', f'__ns:=/{ROBOT}', *params_files(1), '-p', f'pose_timeout:={TIMEOUT}',
        '-p', f'reference_timeout:={TIMEOUT}', '-p', 'safety.enabled:=true',
        '-p', f'safety.neighbours:=[{NEIGHBOUR}]', '-r', f'/{NEIGHBOUR}/pose:={MOCAP}'],
        ros_env, tmp_path)
    try:
        with ProbeNode(ros_env) as probe:
            h = Harness(probe)
            # never heard of the neighbour: zero voltages, waiting for it
            np.testing.assert_array_equal(h.step(neighbour=None), [0.0, 0.0])
            assert h.reported('waiting', f'neighbour {NEIGHBOUR}'), h.statuses
            for _ in range(5):
                u = h.step()
            assert _controls(u), u
            for bad, words in (('frame', ("'odom'",)), ('nan', ('non-finite',)),
                               ('stale', ('stale',))):
                if bad == 'stale':   # no neighbour pose, and our pose 2.1 s later
                    u = h.step(neighbour=None, advance_ns=int((TIMEOUT + 0.1) * 1e9))
                else:
                    u = h.step(neighbour=bad)
                np.testing.assert_array_equal(u, [0.0, 0.0], err_msg=bad)
                assert h.reported('failsafe', f'neighbour {NEIGHBOUR}', 'safety.range',
                                  *words), (bad, h.statuses[-3:])
                for _ in range(3):   # good poses again: it resumes by itself
                    u = h.step()
                assert _controls(u), (bad, u)
            probe.spin_until(lambda: h.statuses and h.statuses[-1][1].get(
                'neighbour_poses_rejected') == '2', 5, 'the counts on /diagnostics')
            values = h.statuses[-1][1]
            assert values['neighbours_stale'] == '1', values
            assert values['neighbours'] == f'{NEIGHBOUR}:ok', values
            assert values['safety'] in ('inactive', 'filtered'), values
        log = output_of(proc)
        assert f'neighbour {NEIGHBOUR} pose frame' in log and 'non-finite' in log, log
    finally:
        stop_nodes([proc])


@pytest.mark.ros
@pytest.mark.timeout(90)
def test_invalid_safety_and_schedule_parameters_stop_the_node(ros_env):
    base = ['-r', f'__ns:=/{ROBOT}', *params_files(1), '-p', 'safety.enabled:=true']

    def changes(times, rho, theta):
        return ['-p', f'formation.changes.time:={times}', '-p', f'formation.changes.rho:={rho}',
                '-p', f'formation.changes.theta:={theta}']
    cases = [(changes('[5.0, 2.0]', '[1.0, 2.0]', '[0.1, 0.2]'), 'formation.changes.time'),
             (changes('[5.0]', '[1.0, 2.0]', '[0.1]'), 'formation.changes.rho'),
             (['-p', 'safety.arena:=[1.0, 0.0, 0.0, 1.0]'], 'safety.arena'),
             (['-p', f'safety.neighbours:=[{NEIGHBOUR}, {NEIGHBOUR}]'], 'safety.neighbours')]
    assert_invalid_configurations([('follower_controller', [*base, *extra], name)
                                   for extra, name in cases], ros_env)
