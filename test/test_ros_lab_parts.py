"""
Issue #14 §1 over DDS: per-node remaps in a follower_team process.

(The two-bringups-one-team test is in test_ros_multi_bringup.py.)
"""

import subprocess
import sys

import pytest
from ros_test_utils import params_files, ProbeNode, ROOT, stop_nodes

# the real-time tier (issue #20): wall-clock DDS timing, `make test-realtime`
pytestmark = pytest.mark.realtime


def _subscriptions(probe, robot):
    node = probe.node
    return {name for name, _types in node.get_subscriber_names_and_types_by_node(
        'follower_controller', f'/{robot}')}


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_a_remap_in_a_follower_team_reaches_that_node_only(ros_env, tmp_path):
    log = open(tmp_path / 'team.log', 'w')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'wmr_formation_ros.nodes.follower_team', 'follower_1',
         'follower_2', 'follower_1:pose=/vrpn_mocap/robot1/pose', '--ros-args',
         *params_files(1)], env=ros_env, stdout=log, stderr=subprocess.STDOUT,
        cwd=str(ROOT), start_new_session=True)
    proc.log_path, proc.log_file = tmp_path / 'team.log', log
    try:
        with ProbeNode(ros_env) as probe:
            def wired():
                try:
                    return ('/vrpn_mocap/robot1/pose' in _subscriptions(probe, 'follower_1')
                            and '/follower_2/pose' in _subscriptions(probe, 'follower_2'))
                except Exception:   # noqa: B902 - the node is not discovered yet
                    return False
            probe.spin_until(wired, 40, 'both followers subscribed')
            assert '/follower_1/pose' not in _subscriptions(probe, 'follower_1')
            assert '/vrpn_mocap/robot1/pose' not in _subscriptions(probe, 'follower_2')
    finally:
        codes = stop_nodes([proc])
    assert codes == [0], (tmp_path / 'team.log').read_text()
