"""A real-time team of four followers: ROS graph contract and convergence."""

from conftest import make_ros_env
import numpy as np
import pytest
from rclpy.qos import ReliabilityPolicy
from ros_test_utils import (initial_formation_errors, params_files, ProbeNode, start_node,
                            stop_nodes)
from std_srvs.srv import Trigger

from wmr_formation_ros.core.simulation import Scenario
from wmr_formation_ros.interface.record import read_record

# the real-time tier (issue #20): wall-clock DDS timing, `make test-realtime`
pytestmark = pytest.mark.realtime

SIM_DURATION = 18.0   # s of wall time; the leader starts ~1-3 s after the simulator
LAST = 3.0            # s at the end over which the formation error is checked
# Offline (simulate(Scenario.load(1), 'proposed', 20)): ||e|| < 0.055 m over the last 5 s,
# settled (< 0.1 m) after 4.4-5.9 s.  Real time adds stamp jitter and a late start;
# 0.3 m is ~5x the offline error, far below the 3-4 m initial errors.
ERROR_BOUND = 0.3
VOLTAGE_LIMIT = 24.0


@pytest.fixture(scope='module')
def team(tmp_path_factory):
    """Start followers, leader (autostart off) and simulator; start the leader."""
    tmp = tmp_path_factory.mktemp('team')
    env = make_ros_env(tmp / 'ros_log')
    scenario = Scenario.load(1)
    files = params_files(1)
    record = tmp / 'realtime.npz'
    procs = [start_node('follower_controller', ['-r', f'__ns:=/{r}', *files], env, tmp, tag=r)
             for r in scenario.robots]
    procs.append(start_node('virtual_leader', [*files, '-p', 'autostart:=false'], env, tmp))
    sim = start_node('plant_simulator', [*files, '-p', f'duration:={SIM_DURATION}',
                                         '-p', f'record_path:={record}'], env, tmp)
    expected = {'/virtual_leader', '/plant_simulator'} | {
        f'/{r}/follower_controller' for r in scenario.robots}
    try:
        with ProbeNode(env) as probe:
            def names():
                return {(ns.rstrip('/') + '/' + n) for n, ns in
                        probe.node.get_node_names_and_namespaces()}
            probe.spin_until(lambda: expected <= names(), 30, 'the team nodes')
            probe.spin_for(0.5)
            client = probe.node.create_client(Trigger, '/virtual_leader/start')
            response = probe.call(client, Trigger.Request(), resend=1.0)
            assert response.success, response.message
            yield {'probe': probe, 'sim': sim, 'procs': procs, 'record': record,
                   'scenario': scenario, 'tmp': tmp, 'expected_nodes': expected,
                   'names': names}
    finally:
        stop_nodes(procs + [sim])


@pytest.mark.ros
@pytest.mark.timeout(90)
def test_graph_matches_contract(team):
    probe, scenario = team['probe'], team['scenario']
    node = probe.node
    assert team['expected_nodes'] <= team['names']()
    want = {'/leader/reference': 'trajectory_msgs/msg/MultiDOFJointTrajectory'}
    for r in scenario.robots:
        want[f'/{r}/pose'] = 'geometry_msgs/msg/PoseStamped'
        want[f'/{r}/wheel_voltages'] = 'std_msgs/msg/Float64MultiArray'
        want[f'/{r}/ground_truth'] = 'nav_msgs/msg/Odometry'

    def topics():
        return dict(node.get_topic_names_and_types())

    def endpoints_known():
        # a topic is on the graph with its first endpoint; every follower's reader and
        # writer, the simulator's and the leader's writers may be discovered later (0.5 s
        # later under a 2-core load: loaded real-time run 12 of 2026-12-17), so wait for
        # all of them before the assertions below
        for r in scenario.robots:
            if not any(s.node_namespace == f'/{r}'
                       for s in node.get_subscriptions_info_by_topic(f'/{r}/pose')):
                return False
            for topic in (f'/{r}/wheel_voltages', f'/{r}/ground_truth'):
                if not node.get_publishers_info_by_topic(topic):
                    return False
        readers = {s.node_namespace
                   for s in node.get_subscriptions_info_by_topic('/leader/reference')}
        return (bool(node.get_publishers_info_by_topic('/leader/reference'))
                and {f'/{r}' for r in scenario.robots} <= readers)
    probe.spin_until(lambda: all(t in topics() for t in want) and endpoints_known(), 20,
                     'the contract topics and their endpoints')
    have = topics()
    for topic, msg_type in want.items():
        assert have[topic] == [msg_type], topic
    assert '/clock' not in have   # real time: nobody publishes sim time
    for r in scenario.robots:
        subs = node.get_subscriptions_info_by_topic(f'/{r}/pose')
        follower = [s for s in subs if s.node_namespace == f'/{r}']
        assert [s.node_name for s in follower] == ['follower_controller']
        assert follower[0].qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
        pubs = node.get_publishers_info_by_topic(f'/{r}/wheel_voltages')
        owners = [(p.node_namespace, p.node_name) for p in pubs]
        assert owners == [(f'/{r}', 'follower_controller')]
        assert pubs[0].qos_profile.reliability == ReliabilityPolicy.RELIABLE
        truth = node.get_publishers_info_by_topic(f'/{r}/ground_truth')
        assert [p.node_name for p in truth] == ['plant_simulator']
    leader = node.get_publishers_info_by_topic('/leader/reference')
    assert [p.node_name for p in leader] == ['virtual_leader']
    readers = {s.node_namespace for s in
               node.get_subscriptions_info_by_topic('/leader/reference')}
    assert {f'/{r}' for r in scenario.robots} <= readers


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(90)
def test_realtime_scenario_1_converges(team):
    sim = team['sim']
    assert sim.wait(SIM_DURATION + 30) == 0, (team['tmp'] / 'plant_simulator.log').read_text()
    rho, theta = team['scenario'].formation()
    series = read_record(team['record'], rho, theta)
    t = series['t']
    assert t[-1] > SIM_DURATION - 1.0
    assert len(t) > 0.8 * 50 * SIM_DURATION   # the 50 Hz loop kept up
    error = np.linalg.norm(series['e'], axis=2)
    last = t >= t[-1] - LAST
    assert np.all(np.isfinite(error[last]))
    assert error[last].max() < ERROR_BOUND, error[last].max(axis=0)
    # it did have to converge: the record starts at the initial poses, far from the slots
    # of the leader's held start (not the first row with a reference: the simulator's
    # reference subscription can match the leader a few s late, DDS discovery)
    scenario = team['scenario']
    assert series['pose'][0] == pytest.approx(scenario.initial_poses())
    assert initial_formation_errors(scenario, series['pose'][0]).min() > 1.0
    first = int(np.argmax(np.all(np.isfinite(error), axis=1)))
    assert first < len(t) // 2
    assert np.abs(series['u']).max() <= VOLTAGE_LIMIT
    assert np.abs(series['u']).max() > 1.0   # the followers did drive
