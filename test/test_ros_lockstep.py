"""Lockstep ROS run of Scenario 1 reproduces the offline simulator."""

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from ros_test_utils import params_files, ProbeNode, start_node, stop_nodes

from wmr_formation_ros.core.simulation import Scenario, simulate
from wmr_formation_ros.interface.record import read_record, record_metrics

DURATION = 20.0


@pytest.mark.ros
@pytest.mark.timeout(150)
def test_lockstep_scenario_1_matches_offline(ros_env, tmp_path):
    scenario = Scenario.load(1)
    files = params_files(1)
    record = tmp_path / 'lockstep.npz'
    procs = [start_node('follower_controller',
                        ['-r', f'__ns:=/{r}', *files, '-p', 'lockstep:=true'],
                        ros_env, tmp_path, tag=r) for r in scenario.robots]
    procs.append(start_node('virtual_leader', [*files, '-p', 'lockstep:=true',
                                               '-p', 'use_sim_time:=true'], ros_env, tmp_path))
    sim = start_node('plant_simulator', [*files, '-p', 'mode:=lockstep',
                                         '-p', f'duration:={DURATION}',
                                         '-p', f'record_path:={record}'], ros_env, tmp_path)
    leader_times = []   # what the progress display shows (issue #20: it stood at 0.00)

    def take(msg):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if status.name == 'virtual_leader' and 'leader_time' in values:
                leader_times.append(float(values['leader_time']))
    try:
        with ProbeNode(ros_env) as probe:
            probe.node.create_subscription(DiagnosticArray, '/diagnostics', take, 100)
            probe.spin_until(lambda: sim.poll() is not None, 120, 'the end of the run')
        assert sim.returncode == 0, (tmp_path / 'plant_simulator.log').read_text()
    finally:
        stop_nodes(procs + [sim])
    # the leader's time is the simulated time: it advances through the run (~1 report/s;
    # a fast run may give only two reports): in order, and at least one from mid-run
    assert leader_times == sorted(leader_times), leader_times
    assert any(0.0 < t < DURATION - 0.1 for t in leader_times), leader_times
    assert 0.5 * DURATION < max(leader_times) <= DURATION + 0.1, leader_times
    log = (tmp_path / 'plant_simulator.log').read_text()
    assert 'no voltages from' not in log, log   # no step fell back to a timeout
    offline = simulate(scenario, 'proposed', duration=DURATION)
    rho, theta = scenario.formation()
    series = read_record(record, rho, theta)
    assert series['t'].shape == offline.series['t'].shape == (1000,)
    np.testing.assert_allclose(series['pose'], offline.series['pose'], atol=1e-6)
    np.testing.assert_allclose(series['u'], offline.series['u'], atol=1e-6)
    metrics = record_metrics(record, rho, theta)
    for ros_f, off_f in zip(metrics['followers'], offline.metrics['followers']):
        assert ros_f['name'] == off_f['name']
        for key in ('rms_e1', 'rms_e2', 'rms_u1', 'rms_u2', 'max_abs_u_applied',
                    'settling_time_s'):
            assert ros_f[key] == pytest.approx(off_f[key], abs=1e-6), (ros_f['name'], key)
