"""The bringup monitor's progress comes from ``/diagnostics``, not from a topic per step."""

import math

from conftest import make_ros_env, release_domain
from diagnostic_msgs.msg import DiagnosticArray
import pytest
from ros_test_utils import ProbeNode

from wmr_formation_ros.bringup.monitor import Monitor
from wmr_formation_ros.interface import contract
from wmr_formation_ros.interface.diagnostics import OK, status_name
from wmr_formation_ros.ros import qos
from wmr_formation_ros.ros.conversions import diagnostic_msg
from wmr_formation_ros.ros.graph_report import status_array

ROBOTS = ['follower_1', 'follower_2', 'follower_3']


def _follower(robot, values):
    return diagnostic_msg(0, status_name(robot), robot, OK, 'running', 'running', values)


def _leader(leader_time):
    return status_array(0, 'virtual_leader', 'leader', OK, 'running',
                        (('state', 'running'), ('leader_time', leader_time), ('missing', '')))


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_progress_reads_leader_time_and_reported_errors(tmp_path):
    env = make_ros_env(tmp_path / 'ros_log')
    monitor = Monitor(int(env['ROS_DOMAIN_ID']), ROBOTS, simulator=True, states=False)
    try:
        # a passive monitor with progress reads /diagnostics only: no pose, ground truth
        # or reference subscription, so the simulator builds no ground truth for it
        assert set(monitor.subscriptions) == {contract.DIAGNOSTICS.name}
        receipt = monitor.last_receipt
        with ProbeNode(env) as probe:
            pub = probe.node.create_publisher(DiagnosticArray, contract.DIAGNOSTICS.name,
                                              qos.DIAGNOSTICS)
            probe.spin_until(lambda: pub.get_subscription_count() > 0, 20, 'the monitor')

            def publish_until(messages, predicate):
                for _ in range(200):
                    for msg in messages:
                        pub.publish(msg)
                    probe.spin_for(0.02)
                    status = monitor.status()
                    if predicate(status):
                        return status
                raise AssertionError(f'status stayed {status}')

            # followers report before the leader: no progress yet
            publish_until([_follower('follower_1', {'e1': 0.3, 'e2': 0.4})],
                          lambda s: monitor.errors['follower_1'] == pytest.approx(0.5))
            assert monitor.status() is None
            status = publish_until(
                [_leader('12.500'),
                 _follower('follower_2', {'e1': -1.2, 'e2': 0.5}),   # the worst: 1.3 m
                 _follower('follower_3', {}),                      # not controlling: NaN
                 status_array(0, 'other', 'leader', OK, 'x', (('leader_time', 'abc'),)),
                 status_array(0, 'other', 'follower_1', OK, 'x', (('e1', '1'),))],
                lambda s: s is not None and s[1] == pytest.approx(1.3))
            assert status == (12.5, pytest.approx(1.3))
            assert math.isnan(monitor.errors['follower_3'])
            assert monitor.errors['follower_1'] == pytest.approx(0.5)   # malformed: ignored
            # /diagnostics goes on after the last step: it does not keep drain() waiting
            assert monitor.last_receipt == receipt
    finally:
        monitor.close()
        release_domain(env['ROS_DOMAIN_ID'])
