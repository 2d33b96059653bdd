"""
Issue #5: one follower process against untrusted inputs over DDS.

Every bad input is answered with zero voltages and a fail-safe controller state,
the follower recovers by itself on good data, times out missing poses and
references, reports the fail-safe in ``/diagnostics`` and never publishes a
non-finite or over-limit voltage nor exits.
"""

import re
import signal
import subprocess
import sys
import time

from conftest import make_ros_env
from follower_driver import FollowerDriver, REFERENCE_LAG_NS
import numpy as np
import pytest
from ros_test_utils import output_of, params_files, ProbeNode, ROOT, start_node, stop_nodes

from wmr_formation_ros.core.timing import to_s
from wmr_formation_ros.interface.diagnostics import ERROR, INDEX, OK, WARN
from wmr_formation_ros.ros.conversions import pose_to_msg, time_to_ns

# the real-time tier (issue #20): wall-clock DDS timing, `make test-realtime`
pytestmark = pytest.mark.realtime

ROBOT = 'follower_1'
LIMIT = 24.0
POSE_TIMEOUT = REFERENCE_TIMEOUT = 0.5
PERIOD = 0.02
# The follower runs on the wall clock: stamps are "now"; the probe shares the machine.
SLACK = 0.15   # s of scheduling/DDS latency allowed on a loaded 2-core machine
TIMEOUT_LINE = re.compile(r'fail-safe: pose timeout \(([0-9.]+) s without pose\)')


def assert_failsafe(row):
    """State row of a step answered with zero voltages."""
    assert row[INDEX['failsafe']] == 1.0
    assert row[INDEX['u_r']] == 0.0 and row[INDEX['u_l']] == 0.0


def assert_controlled(row):
    """State row of a normally controlled step (commanded: a resume ramps from zero)."""
    assert row[INDEX['failsafe']] == 0.0
    u = row[[INDEX['u_r_cmd'], INDEX['u_l_cmd']]]
    assert np.all(np.isfinite(u)) and np.abs(u).max() > 1e-3
    sent = row[[INDEX['u_r'], INDEX['u_l']]]
    assert np.all(np.isfinite(sent)) and np.abs(sent).max() <= LIMIT


def _status_after(d, first, *levels):
    """1 + index of the first status from ``first`` on at one of ``levels``, else 0."""
    return next((k + 1 for k in range(first, len(d.diagnostics))
                 if d.diagnostics[k].level in [bytes([lv]) for lv in levels]), 0)


def _stamped_after(d, stamp_ns):
    """``(stamp ns, [u_r, u_l])`` of the follower's stamped commands after ``stamp_ns``."""
    return [(time_to_ns(m.header.stamp), list(m.effort)) for m in d.stamped
            if time_to_ns(m.header.stamp) > stamp_ns]


def _set_quaternion(msg, x, y, z, w):
    q = msg.pose.orientation
    q.x, q.y, q.z, q.w = x, y, z, w
    return msg


@pytest.fixture(scope='module')
def follower(tmp_path_factory):
    """Start a follower with default timeouts and condition (55) enforced."""
    tmp = tmp_path_factory.mktemp('safety_follower')
    env = make_ros_env(tmp / 'ros_log')
    proc = start_node('follower_controller',
                      ['-r', f'__ns:=/{ROBOT}', *params_files(1),
                       '-p', 'allow_condition_55_violation:=false',
                       # these tests resume after fail-safes of 1-1.5 s (issue #5); the
                       # disarm after resume_window (issue #19) is tested elsewhere
                       '-p', 'resume_window:=5.0'], env, tmp)
    try:
        with ProbeNode(env) as probe:
            # the scripted pose: near follower_1's formation place, moving
            driver = FollowerDriver(probe, ROBOT, drift=(0.01, 0.004, 0.01), stamped=True)
            for _ in range(5):
                driver.good()
            yield proc, driver
    finally:
        stop_nodes([proc])


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_bad_poses_fail_safe_and_recover(follower):
    proc, d = follower
    assert_controlled(d.good())
    nan = float('nan')
    cases = {
        'nan position': lambda: pose_to_msg(np.array([nan, 0.0, 0.0]), d.now_ns(), 'world'),
        'inf position': lambda: pose_to_msg(np.array([1.0, np.inf, 0.0]), d.now_ns(),
                                            'world'),
        'nan quaternion (lost body)': lambda: _set_quaternion(d.pose_msg(), nan, nan, nan, nan),
        'non-unit quaternion': lambda: _set_quaternion(d.pose_msg(), 0.0, 0.0, 0.0, 1.2),
        'wrong frame': lambda: d.pose_msg(frame='odom'),
        'stamp in the future': lambda: d.pose_msg(stamp=d.now_ns() + 5_000_000_000),
        'implausible position': lambda: pose_to_msg(np.array([1e300, 0.0, 0.0]), d.now_ns(),
                                                    'world'),
    }
    for name, make in cases.items():
        first = len(d.diagnostics)
        row = d.bad(make())
        try:
            assert_failsafe(row)
        except AssertionError as exc:
            raise AssertionError(f'{name}: not rejected') from exc
        # the follower publishes its status at once on the change, in order: an ERROR
        # naming the fail-safe, then OK/WARN on good data (how late this process
        # receives them is not the follower's)
        d.probe.spin_until(lambda: _status_after(d, first, ERROR), 5, f'{name}: ERROR')
        first = _status_after(d, first, ERROR)
        assert d.diagnostics[first - 1].message.startswith('failsafe:'), name
        assert_controlled(d.good())   # recovers at once on good data
        d.probe.spin_until(lambda: _status_after(d, first, OK, WARN), 5, f'{name}: recovered')
    assert proc.poll() is None


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_repeated_and_reordered_poses_are_dropped_without_output_and_counted(follower):
    _proc, d = follower
    assert_controlled(d.good())
    volts = len(d.voltages)
    for msg in (d.pose_msg(stamp=d.last_stamp), d.pose_msg(stamp=d.last_stamp - 10_000_000),
                d.pose_msg(stamp=d.last_stamp)):
        d.pose_pub.publish(msg)
    d.probe.spin_for(0.3)
    assert len(d.voltages) == volts   # no answer at all, in particular no zero volts
    row = d.good()
    assert_controlled(row)

    def counted():   # the periodic diagnostics (1 Hz) count the dropped poses
        values = {kv.key: kv.value for kv in d.diagnostics[-1].values}
        return int(values['poses_repeated']) >= 2 and int(values['poses_out_of_order']) >= 1
    d.probe.spin_until(counted, 5, 'the dropped poses counted on /diagnostics')


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_rejections_are_logged_once_per_burst(follower):
    proc, d = follower
    d.good()
    before = output_of(proc).count("fail-safe: pose frame 'map'")
    for _ in range(4):
        assert_failsafe(d.bad(d.pose_msg(frame='map')))
    d.good()
    d.probe.spin_for(0.2)
    assert output_of(proc).count("fail-safe: pose frame 'map'") - before == 1


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_bad_references_fail_safe(follower):
    _proc, d = follower
    d.good()

    def nan_velocity(msg):
        msg.points[0].velocities[0].linear.x = float('nan')

    def nan_rotation(msg):
        q = msg.points[0].transforms[0].rotation
        q.x = q.y = q.z = q.w = float('nan')

    for name, kwargs in (('nan velocity', {'corrupt': nan_velocity}),
                         ('nan orientation', {'corrupt': nan_rotation}),
                         ('wrong frame', {'frame': 'odom'})):
        d.reference(d.now_ns() - 2_000_000, **kwargs)
        d.probe.spin_for(0.05)
        row = d.bad(d.pose_msg())
        try:
            assert_failsafe(row)
        except AssertionError as exc:
            raise AssertionError(f'reference {name}: not rejected') from exc
        assert_controlled(d.good())


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_pose_timeout_zeroes_then_reinitialises(follower):
    proc, d = follower
    earlier = len(TIMEOUT_LINE.findall(output_of(proc)))
    for _ in range(10):
        row = d.good()
    sent = d.first_publish   # the last pose was published after this
    assert np.abs(row[[INDEX['z_dot_hat1'], INDEX['z_dot_hat2']]]).max() > 0.0
    d.probe.spin_for(0.05)   # the answer to the last pose
    count = len(d.voltages)
    # references keep coming (50 Hz), poses stop
    deadline = time.monotonic() + POSE_TIMEOUT + 1.0
    while time.monotonic() < deadline:
        d.reference(d.now_ns())
        d.probe.spin_for(PERIOD)
    after = [(t - sent, u) for t, u in zip(d.voltage_times[count:], d.voltages[count:])]
    zeros = [t for t, u in after if not u.any()]
    assert zeros, 'no zero voltages after the pose timeout'
    assert zeros[0] >= POSE_TIMEOUT   # causal: not before the deadline
    # the deadline as the follower measured it (this process may receive late); the
    # allowance is the follower's own wake-up on this machine (a real-time promise)
    gaps = [float(g) for g in TIMEOUT_LINE.findall(output_of(proc))[earlier:]]
    assert gaps and POSE_TIMEOUT <= gaps[0] <= POSE_TIMEOUT + PERIOD + SLACK, gaps
    assert all(not u.any() for _, u in after)          # nothing but zeros
    # kept at zero at about the control rate, by the follower's own stamps of its
    # watchdog zeros (when this process received them is not the follower's)
    d.probe.spin_until(lambda: _stamped_after(d, d.last_stamp), 5, 'a stamped zero')
    first = _stamped_after(d, d.last_stamp)[0][0]
    assert first >= d.last_stamp + POSE_TIMEOUT * 1e9   # by its clock, after the time-out
    d.probe.spin_until(lambda: _stamped_after(d, first + 0.5e9), 5,
                       'the zeros stamped 0.5 s after the first')
    commands = _stamped_after(d, d.last_stamp)
    assert all(u == [0.0, 0.0] for _, u in commands)
    window = [t for t, _ in commands if t <= first + 0.5e9]
    assert len(window) >= 0.5 * (1.0 - SLACK) / PERIOD, np.diff(window) * 1e-9
    d.probe.spin_for(0.05)
    assert any(s.message == 'failsafe: pose timeout' or 'pose timeout' in s.message
               for s in d.diagnostics[-3:])
    assert d.diagnostics[-1].level == bytes([ERROR])
    row = d.good()   # poses return: resumed, observer restarted on the measurement
    assert_controlled(row)
    np.testing.assert_array_equal(row[[INDEX['z_dot_hat1'], INDEX['z_dot_hat2']]], 0.0)
    assert_controlled(d.good())
    assert proc.poll() is None


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_stale_reference_zeroes(follower):
    _proc, d = follower
    d.good()
    fresh = d.last_stamp - REFERENCE_LAG_NS   # the newest reference the follower accepted
    lag = 0.8   # s; reference_timeout = 0.5 s
    rows = []
    start = time.monotonic()
    while time.monotonic() < start + 2 * lag:
        # references keep coming but lag the poses by 0.8 s: ignored while older than the
        # last one, then accepted (fresh receipt) yet stale at the pose stamp
        d.reference(d.now_ns() - int(lag * 1e9))
        d.probe.spin_for(0.005)
        rows.append(d.good(ref=False))
    # by the stamps (not by when this process sent or received): every pose stamped more
    # than reference_timeout after the newest reference of the follower is refused
    late = [r for r in rows if r[INDEX['t']] > to_s(fresh) + REFERENCE_TIMEOUT + 1e-6]
    assert len(late) >= 10 and all(r[INDEX['failsafe']] == 1.0 for r in late)
    assert all(r[INDEX['u_r']] == 0.0 and r[INDEX['u_l']] == 0.0 for r in late)
    # references 0.8 s in the past are a new time line: a restarted leader, which
    # disarms the follower (issue #19); nothing moves until ~/arm
    row = d.good()
    assert row[INDEX['u_r']] == 0.0 and row[INDEX['u_l']] == 0.0
    assert 'leader restarted' in output_of(_proc)
    assert d.trigger(d.arm_client).success
    assert_controlled(d.good())   # the leader is back


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_garbage_never_yields_bad_voltages(follower):
    proc, d = follower
    rng = np.random.default_rng(5)
    specials = np.array([np.nan, np.inf, -np.inf, 1e308, -1e308, 0.0, 1e-300])
    for i in range(120):
        msg = d.pose_msg()
        if i % 4:
            values = rng.choice(specials, 7) if i % 3 else rng.normal(0, 1e3, 7)
            p, q = msg.pose.position, msg.pose.orientation
            p.x, p.y, p.z, q.x, q.y, q.z, q.w = (float(v) for v in values)
            msg.header.stamp.sec = int(rng.integers(0, 2 ** 31 - 1))
        d.reference(d.now_ns())
        d.pose_pub.publish(msg)
        d.probe.spin_for(0.005)
    d.probe.spin_for(0.3)
    d.good()
    u = np.array(d.voltages)
    assert np.all(np.isfinite(u)) and np.abs(u).max() <= LIMIT
    assert proc.poll() is None, output_of(proc)


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_runtime_parameters_validated(follower):
    _proc, d = follower
    for name, value, reason in (
            ('voltage_limit', 30.0, "'hardware_voltage_limit'"),
            ('proposed.omega', [0.5, 0.5], 'condition (55)'),
            ('formation.theta', 1.56, 'badly conditioned'),
            ('pose_timeout', 0.0, "'pose_timeout'"),
            ('formation.transition_time', 0.0, "'formation.transition_time'")):
        result = d.set_parameter(name, value, timeout=10.0)
        assert not result.successful, name
        assert reason in result.reason, (name, result.reason)
    assert_controlled(d.good())
    all_u = np.array(d.voltages)
    assert np.all(np.isfinite(all_u)) and np.abs(all_u).max() <= LIMIT


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_invalid_startup_configuration_is_refused(tmp_path):
    env = make_ros_env(tmp_path / 'ros_log')
    bad_yaml = tmp_path / 'malformed.yaml'
    bad_yaml.write_text('/**:\n  ros__parameters:\n    formation: [1, 2\n')
    base = ['-r', '__ns:=/follower_1', *params_files(1)]
    # a file loaded last: rcl lets a later --params-file win over -p for keys that a
    # later file (corrections.yaml) also sets
    omega = tmp_path / 'omega.yaml'
    omega.write_text('/**:\n  ros__parameters:\n    allow_condition_55_violation: false\n'
                     '    proposed:\n      omega: [0.5, 0.5]\n')
    cases = [
        (['-p', 'voltage_limit:=30.0'], "'hardware_voltage_limit'"),
        (['--params-file', str(omega)], 'condition (55)'),
        (['-p', 'pose_timeout:=0.0'], "'pose_timeout'"),
        (['-p', 'controller:=pid'], "'controller'"),
        (['--params-file', str(bad_yaml)], 'params file'),
    ]
    theta = tmp_path / 'theta.yaml'
    theta.write_text('/follower_1/follower_controller:\n  ros__parameters:\n'
                     '    formation:\n      theta: 1.56\n')
    cases.append((['--params-file', str(theta)], 'badly conditioned'))
    procs = [subprocess.Popen([sys.executable, '-m', 'wmr_formation_ros.nodes.follower_controller',
                               '--ros-args', *base, *extra], env=env, cwd=str(ROOT),
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for extra, _ in cases]
    # the paper variant violates (55) through Omega: allowed there, with a warning
    paper = start_node('follower_controller', ['-r', '__ns:=/follower_1',
                                               *params_files(1, 'paper')], env, tmp_path)
    try:
        for proc, (extra, text) in zip(procs, cases):
            out, _ = proc.communicate(timeout=40)
            assert proc.returncode == 2, (extra, out)
            assert 'invalid configuration' in out and text in out, (extra, out)
        deadline = time.monotonic() + 30
        while 'condition (55) violated' not in output_of(paper):
            assert paper.poll() is None and time.monotonic() < deadline, output_of(paper)
            time.sleep(0.1)
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        assert stop_nodes([paper], sig=signal.SIGTERM) == [0]
