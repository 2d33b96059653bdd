"""A real-time team starts together: the leader holds its reference until all are ready."""

import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
import pytest
from rclpy.qos import QoSProfile
from ros_test_utils import params_files, ProbeNode, ROOT, start_node, stop_nodes
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from wmr_formation_ros.core.leader import build_leader
from wmr_formation_ros.core.simulation import Scenario
from wmr_formation_ros.interface.diagnostics import ERROR, INDEX, status_name
from wmr_formation_ros.ros import qos

# the real-time tier (issue #20): wall-clock DDS timing, `make test-realtime`
pytestmark = pytest.mark.realtime

TEAM_8 = 'team_8_figure_eight'
PERIOD = 0.02   # s, control_period of config/paper.yaml (and the simulator's 50 Hz)
DEEP = QoSProfile(depth=1000)   # reliable; no row is overwritten while the probe is busy


def start_node_team(robots, files, env, tmp_path):
    """One ``follower_team`` process hosting ``robots``."""
    log_path = tmp_path / f'team_{robots[0]}.log'
    out = open(log_path, 'w')
    proc = subprocess.Popen([sys.executable, '-m', 'wmr_formation_ros.nodes.follower_team',
                             *robots, '--ros-args', *files], env=env, stdout=out,
                            stderr=subprocess.STDOUT, cwd=str(ROOT), start_new_session=True)
    proc.log_path, proc.log_file = log_path, out
    return proc


def start_time(scenario, msg):
    """
    Wall time at which the leader started moving, from one moving reference.

    The reference stamped ``s`` holds the trajectory at leader time ``s - start``: find
    that time on the trajectory (the probe may have matched the leader after the start).
    """
    leader = build_leader(scenario.leader_params())
    x = msg.points[0].transforms[0].translation
    taus = np.arange(0.0, 5.0, 1e-4)
    p = np.array([leader.reference(tau).p[:2] for tau in taus])
    best = int(np.argmin(np.hypot(p[:, 0] - x.x, p[:, 1] - x.y)))
    assert np.hypot(*(p[best] - [x.x, x.y])) < 1e-4, 'reference not on the trajectory'
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9 - taus[best]


def _missing(status):
    return next(kv.value for kv in status.values if kv.key == 'missing')


def _moving(msg):
    v = msg.points[0].velocities[0]
    return abs(v.linear.x) + abs(v.linear.y) + abs(v.angular.z) > 0.0


@pytest.mark.ros
@pytest.mark.timeout(150)
def test_eight_followers_start_moving_within_one_control_period(ros_env, tmp_path):
    scenario = Scenario.load(TEAM_8)
    robots = scenario.robots
    assert len(robots) == 8
    files = params_files(None) + ['--params-file', str(scenario.files[-1])]
    # two follower_team processes of four (CPU of a 2-core machine); discovery still
    # reaches each follower node at its own time, which is what the leader must wait for
    procs = [start_node_team(robots[j:j + 4], files, ros_env, tmp_path) for j in (0, 4)]
    procs.append(start_node('plant_simulator', files, ros_env, tmp_path))
    refs, rows = [], {r: [] for r in robots}
    try:
        with ProbeNode(ros_env) as probe:
            node = probe.node
            node.create_subscription(MultiDOFJointTrajectory, '/leader/reference',
                                     lambda m: refs.append(m), qos.REFERENCE_SUB)
            subs = [node.create_subscription(
                Float64MultiArray, f'/{r}/controller_state',
                lambda m, r=r: rows[r].append(np.array(m.data)), DEEP)
                for r in robots]
            probe.spin_until(lambda: all(s.get_publisher_count() for s in subs), 60,
                             'the followers')
            probe.spin_until(lambda: all(rows.values()), 30, 'every follower answering')
            # the leader with its defaults: autostart, wait_for_team over `robots`
            procs.append(start_node('virtual_leader', files, ros_env, tmp_path))

            def started():
                first = next((m for m in refs if _moving(m)), None)
                if first is None:
                    return False
                t = first.header.stamp.sec + first.header.stamp.nanosec * 1e-9
                return all(x[INDEX['t']] > t + 0.5 for x in (r[-1] for r in rows.values()))
            probe.spin_until(started, 60, 'the team to move')
    finally:
        stop_nodes(procs)
    t_start = start_time(scenario, next(m for m in refs if _moving(m)))
    log = (tmp_path / 'virtual_leader.log').read_text()
    assert 'every follower is ready' in log, log
    moving_from = {}
    for robot, data in rows.items():
        data = np.array(data)
        controlling = data[:, INDEX['failsafe']] == 0.0
        # ready before the leader moved: it controlled towards the held reference
        assert np.any(controlling & (data[:, INDEX['t']] < t_start)), robot
        after = data[controlling & (data[:, INDEX['t']] >= t_start), INDEX['t']]
        moving_from[robot] = after.min()
    spread = max(moving_from.values()) - min(moving_from.values())
    around = {r: [(round(x[0] - t_start, 4), x[INDEX['failsafe']]) for x in rows[r]
                  if abs(x[0] - t_start) < 0.1] for r in robots}
    assert spread <= PERIOD * 1.01, around


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_leader_names_missing_followers_after_ready_timeout_and_keeps_holding(
        ros_env, tmp_path):
    files = params_files(1)
    leader = start_node('virtual_leader', [*files, '-p', 'ready_timeout:=2.0',
                                           '-p', 'robots:=[follower_1, follower_9]'],
                        ros_env, tmp_path)
    refs, leader_status = [], []
    try:
        with ProbeNode(ros_env) as probe:
            node = probe.node
            node.create_subscription(MultiDOFJointTrajectory, '/leader/reference',
                                     refs.append, qos.REFERENCE_SUB)
            node.create_subscription(
                DiagnosticArray, '/diagnostics',
                lambda m: leader_status.extend(s for s in m.status
                                               if s.name == 'virtual_leader'), 10)
            diag = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
            ready = DiagnosticArray(status=[DiagnosticStatus(
                name=status_name('follower_1'), hardware_id='follower_1',
                values=[KeyValue(key='state', value='running')])])

            def timed_out():
                diag.publish(ready)   # follower_1 is ready, follower_9 never reports
                return any(s.level == bytes([ERROR]) and _missing(s) == 'follower_9'
                           for s in leader_status)
            probe.spin_until(timed_out, 30, 'the ready time-out naming follower_9 only')
            error = next(s for s in leader_status if s.level == bytes([ERROR]))
            assert 'follower_9' in error.message and 'ready_timeout' in error.message
            probe.spin_for(0.5)
            assert refs and not any(_moving(m) for m in refs)   # still holding
            response = probe.call(node.create_client(Trigger, '/virtual_leader/start'),
                                  Trigger.Request(), resend=1.0)
            assert response.success
            probe.spin_until(lambda: _moving(refs[-1]), 10, 'a moving reference')
    finally:
        stop_nodes([leader])
    assert 'follower_9 (no diagnostics)' in (tmp_path / 'virtual_leader.log').read_text()
