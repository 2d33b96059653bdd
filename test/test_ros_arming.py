"""
Issue #14 over DDS: arming, ramp, locked parameters, two leaders, injected faults.

A follower process starts disarmed, is armed by ``~/arm``, ramps its voltage up,
refuses safety-parameter changes while armed, fails safe with two leaders, and
sends zero voltages with an ERROR on every fault path (injected).

No timing is asserted beyond generous time-outs (2-core machine).
"""

import os
import signal
import subprocess
import sys
import time

from conftest import make_ros_env, release_domain
from follower_driver import FollowerDriver
import numpy as np
import pytest
from ros_test_utils import params_files, ProbeNode, ROOT, stop_nodes
from trajectory_msgs.msg import MultiDOFJointTrajectory

from wmr_formation_ros.interface.diagnostics import ERROR, INDEX
from wmr_formation_ros.ros import qos

# the real-time tier (issue #20): wall-clock DDS timing, `make test-realtime`
pytestmark = pytest.mark.realtime

ROBOT = 'follower_1'
LIMIT = 24.0
RAMP = 1.0   # s


def start(tmp, env, extra=(), script=None, fault_env=None):
    """Start one follower (``script``: a test wrapper instead of the installed module)."""
    target = [str(ROOT / 'test' / script)] if script else \
        ['-m', 'wmr_formation_ros.nodes.follower_controller']
    log = open(tmp / f'{script or "follower"}.log', 'w')
    proc = subprocess.Popen([sys.executable, *target, '--ros-args', '-r', f'__ns:=/{ROBOT}',
                             *params_files(1, armed=False), '-p', f'arm_ramp_time:={RAMP}',
                             *extra], env=dict(env, **(fault_env or {})), stdout=log,
                            stderr=subprocess.STDOUT, cwd=str(ROOT), start_new_session=True)
    proc.log_path, proc.log_file = tmp / f'{script or "follower"}.log', log
    return proc


def driver(probe):
    """Return the test side of the follower (it creeps along x while poses flow)."""
    return FollowerDriver(probe, ROBOT, drift=(0.002, 0.0, 0.01))


@pytest.fixture(scope='module')
def disarmed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('arming')
    env = make_ros_env(tmp / 'ros_log')
    proc = start(tmp, env)
    try:
        with ProbeNode(env) as probe:
            yield proc, driver(probe)
    finally:
        stop_nodes([proc])
        release_domain(env['ROS_DOMAIN_ID'])


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_disarmed_until_arm_then_the_voltage_ramps_up(disarmed):
    proc, d = disarmed
    refused = d.trigger(d.arm_client)   # no pose or reference yet
    assert not refused.success and 'not ready' in refused.message
    d.steps(70)   # 1.4 s: at least one periodic diagnostics message while poses flow
    assert len(d.voltages) >= 30 and not np.any(d.voltages)   # zeros while disarmed
    state = d.status()
    assert state['state'] == 'disarmed' and state['armed'] == 'false'
    assert state['ready'] == 'true' and state['level'] == 0
    answer = d.trigger(d.arm_client)
    assert answer.success, answer.message
    first = len(d.states)
    d.steps(100)   # 2 s: the ramp (1 s) and beyond
    rows = np.array(d.states[first:])
    controlled = rows[rows[:, INDEX['failsafe']] == 0.0]
    assert len(controlled) > 50
    t = controlled[:, INDEX['t']] - controlled[0, INDEX['t']]
    u = np.abs(controlled[:, [INDEX['u_r'], INDEX['u_l']]]).max(axis=1)
    assert np.all(u <= LIMIT * np.minimum(t / RAMP, 1.0) + 1e-9)   # within the ramp
    assert u[0] == 0.0 and u.max() > 0.1
    assert proc.poll() is None


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_safety_parameters_are_bounded_and_locked_while_armed(disarmed):
    _proc, d = disarmed
    d.arm()
    for name, value, reason in (
            ('pose_timeout', 3600.0, 'pose_timeout'),        # above the descriptor bound
            ('reference_timeout', 1e300, 'reference_timeout'),
            ('pose_timeout', 1.0, 'cannot change while armed'),
            ('max_future_stamp', 0.5, 'cannot change while armed'),
            ('arm_ramp_time', 5.0, 'cannot change while armed'),
            ('voltage_limit', 30.0, 'voltage_limit'),
            ('proposed.delta', 0.05, 'allow_live_gain_changes'),   # gains: issue #19
            ('robot.m_c', 9.0, 'allow_live_gain_changes')):
        result = d.set_parameter(name, value)
        assert not result.successful, name
        assert reason in result.reason, (name, result.reason)
    assert d.set_parameter('voltage_limit', 12.0).successful   # lowering is allowed while armed
    assert d.trigger(d.disarm_client).success
    d.steps(10)
    assert not np.any(d.voltages[-5:])
    assert d.set_parameter('pose_timeout', 1.0).successful     # disarmed: allowed
    assert not d.set_parameter('pose_timeout', 2.5).successful  # still bounded
    assert d.set_parameter('voltage_limit', 24.0).successful


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_a_short_failsafe_resumes_with_the_ramp_a_long_one_disarms(disarmed):
    _proc, d = disarmed
    d.arm()
    d.steps(80)   # past the ramp of arming (1 s)
    d.probe.spin_for(0.8)   # no input: pose time-out after 0.5 s, 0.3 s of fail-safe
    first = len(d.states)
    d.steps(60)
    rows = np.array(d.states[first:])
    controlled = rows[rows[:, INDEX['failsafe']] == 0.0]
    assert len(controlled) > 30   # it resumed by itself (issue #19: within resume_window)
    t = controlled[:, INDEX['t']] - controlled[0, INDEX['t']]
    u = np.abs(controlled[:, [INDEX['u_r'], INDEX['u_l']]]).max(axis=1)
    # the ramp again (1 mV: stamps in float seconds near 1.8e9 s carry ~0.2 us)
    assert np.all(u <= LIMIT * np.minimum(t / RAMP, 1.0) + 1e-3)
    assert u[0] == 0.0 and u.max() > 0.1
    d.probe.spin_for(2.0)   # 1.5 s of fail-safe > resume_window (1 s): disarmed
    count = len(d.voltages)
    d.steps(30)
    assert len(d.voltages) > count and not np.any(d.voltages[count:])
    d.probe.spin_until(lambda: 'resume_window' in d.diagnostics[-1].message, 10,
                       'disarmed after the long fail-safe')
    assert d.status()['armed'] == 'false'


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_two_leaders_fail_safe_until_one_remains(disarmed):
    _proc, d = disarmed
    d.arm()
    d.steps(20)
    second = d.probe.node.create_publisher(MultiDOFJointTrajectory, '/leader/reference',
                                           qos.REFERENCE_PUB)
    d.probe.spin_until(lambda: second.get_subscription_count() > 0, 30, 'the second leader')
    d.steps(20, ref_pub=second)
    count = len(d.states)
    d.steps(20)
    rows = np.array(d.states[count:])
    assert len(rows) and np.all(rows[:, INDEX['failsafe']] == 1.0)
    assert not np.any(rows[:, [INDEX['u_r'], INDEX['u_l']]])
    d.probe.spin_until(lambda: '2 publishers' in d.diagnostics[-1].message, 10, 'the error')
    assert d.diagnostics[-1].level[0] == ERROR
    d.probe.node.destroy_publisher(second)
    d.probe.spin_for(1.5)      # the diagnostics timer sees one publisher again
    count = len(d.states)
    d.steps(20)
    rows = np.array(d.states[count:])
    # the fail-safe outlasted resume_window (1 s, issue #19): disarmed, nothing moves
    assert not np.any(rows[:, [INDEX['u_r'], INDEX['u_l']]])
    d.probe.spin_until(lambda: d.diagnostics[-1].message.startswith('disarmed'), 10,
                       'disarmed after the long fail-safe')
    assert 'resume_window' in d.diagnostics[-1].message
    d.arm()
    count = len(d.states)
    d.steps(20)
    rows = np.array(d.states[count:])
    assert np.any(rows[:, INDEX['failsafe']] == 0.0)


def _faulty(tmp_path, mode):
    env = make_ros_env(tmp_path / 'ros_log')
    proc = start(tmp_path, env, ['-p', 'arm_ramp_time:=0.0'], 'faulty_follower.py',
                 {'FAULT': mode, 'FAULT_AFTER': '20'})
    return env, proc


@pytest.mark.ros
@pytest.mark.timeout(120)
@pytest.mark.parametrize('mode', ['raise', 'nan'])
def test_an_injected_fault_sends_zero_reports_error_and_is_latched(tmp_path, mode):
    env, proc = _faulty(tmp_path, mode)
    try:
        with ProbeNode(env) as probe:
            d = driver(probe)
            d.arm()
            d.steps(90)   # the 20th controlled step fails (margin: late-matched poses)
            u = np.array(d.voltages)
            moving = np.flatnonzero(np.abs(u).max(axis=1) > 0)
            assert len(moving) >= 10
            after = u[moving[-1] + 1:]
            assert len(after) >= 20 and not np.any(after)   # zeros from the fault on
            probe.spin_until(lambda: d.status()['state'] == 'fault', 10, 'the fault state')
            state = d.status()
            assert state['level'] == ERROR and state['armed'] == 'false'
            assert ('injected fault' if mode == 'raise' else 'non-finite command') \
                in state['message']
            assert proc.poll() is None      # the node keeps failing safe
            assert d.trigger(d.arm_client).success   # re-arming clears the fault
            count = len(d.voltages)
            d.steps(10)
            assert np.any(np.array(d.voltages[count:]))
    finally:
        stop_nodes([proc])
        release_domain(env['ROS_DOMAIN_ID'])


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_an_exception_escaping_every_guard_exits_after_zero_volts(tmp_path):
    env, proc = _faulty(tmp_path, 'escape')
    try:
        with ProbeNode(env) as probe:
            d = driver(probe)
            d.arm()
            deadline = time.monotonic() + 30
            while proc.poll() is None and time.monotonic() < deadline:
                d.steps(5)
            assert proc.wait(30) == 1
            probe.spin_for(0.5)
            u = np.array(d.voltages)
            assert np.abs(u).max() > 0 and not np.any(u[-1])   # the last word is zero
        proc.log_file.flush()
        assert 'injected fault' in proc.log_path.read_text()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        stop_nodes([proc])
        release_domain(env['ROS_DOMAIN_ID'])
