"""
Issue #19 item 3 over DDS: the command guard between a follower and a (fake) driver.

Real processes: ``command_guard`` in a robot's namespace, ``test/fake_driver.py``
(subscribes ``motor_voltages`` and writes every message with its CLOCK_MONOTONIC
receive time) and this test's rclpy node publishing stamped commands on
``wheel_voltages_stamped``.  Timing numbers are printed (``-s``) for the report and
asserted only against what the guard promises plus a scheduling margin of a loaded
2-core machine.  The last test checks the follower's own ``wheel_voltages_stamped``.
"""

import re
import signal
import subprocess
import sys
import time

from conftest import make_ros_env, release_domain
from diagnostic_msgs.msg import DiagnosticArray
from follower_driver import FollowerDriver
import numpy as np
import pytest
from ros_test_utils import log_lines, output_of, params_files, ProbeNode, ROOT, start_node, \
    stop_nodes
from sensor_msgs.msg import JointState

from wmr_formation_ros.interface import contract
from wmr_formation_ros.ros import qos
from wmr_formation_ros.ros.conversions import time_to_ns, voltages_to_joint_state
from wmr_formation_ros.supervision.command_guard import WHEEL_JOINTS

# the real-time tier (issue #20): wall-clock DDS timing, `make test-realtime`
pytestmark = pytest.mark.realtime

MS = 1_000_000
TIMEOUT = 0.1        # s, command_timeout of the guard under test
MAX_AGE = 0.1        # s, max_command_age
RATE = 100.0         # Hz, the guard's loop
PERIOD = 1.0 / RATE
SLACK = 0.1          # s the guard may wake late on its own deadline (a loaded 2-core machine)
COMMAND_PERIOD = 0.02   # s, a 50 Hz follower
TIMEOUT_LINE = re.compile(r'command time-out: no accepted command for ([0-9.]+) ms')


class Rig:
    """One robot's command guard, a fake driver and the test's command publisher."""

    def __init__(self, probe, robot, env, tmp):
        self.probe, self.robot = probe, robot
        self.driver_file = tmp / f'{robot}_driver.txt'
        log = open(tmp / f'{robot}_driver.log', 'w')
        self.driver = subprocess.Popen(
            [sys.executable, str(ROOT / 'test' / 'fake_driver.py'), str(self.driver_file),
             '--ros-args', '-r', f'__ns:=/{robot}'], env=env, stdout=log,
            stderr=subprocess.STDOUT, cwd=str(ROOT), start_new_session=True)
        self.driver.log_file = log
        self.guard = start_node('command_guard', [
            '-r', f'__ns:=/{robot}', '-p', f'command_timeout:={TIMEOUT}',
            '-p', f'max_command_age:={MAX_AGE}', '-p', f'rate:={RATE}'], env, tmp,
            tag=f'{robot}_guard')
        node = probe.node
        self.pub = node.create_publisher(JointState, f'/{robot}/wheel_voltages_stamped',
                                         qos.of(contract.WHEEL_VOLTAGES_STAMPED))
        self.diagnostics = []
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 50)
        probe.spin_until(lambda: self.pub.get_subscription_count() > 0
                         and len(self.received()) > 0, 60, 'the guard and the driver')
        # the first messages after discovery arrive late in a burst: warm up, then measure
        self.stream([1.0, 1.0], 1.0)
        probe.spin_until(lambda: self.received()[-1][1:].tolist() == [1.0, 1.0], 5,
                         'the warm-up command at the driver')

    def _on_diagnostics(self, msg):
        for status in msg.status:
            if status.name == f'{self.robot}/command_guard':
                self.diagnostics.append({kv.key: kv.value for kv in status.values})

    def received(self):
        """Return the driver's lines so far: (N, 3) of (receive ns, u_right, u_left)."""
        text = self.driver_file.read_text() if self.driver_file.exists() else ''
        rows = [[float(x) for x in line.split()] for line in text.splitlines()
                if len(line.split()) == 3]
        return np.array(rows).reshape(-1, 3)

    def command(self, u, age=0.0, names=WHEEL_JOINTS, stamp_ns=None):
        """Publish one stamped command, stamped ``age`` s ago (node clock: wall time)."""
        stamp = time.time_ns() - int(age * 1e9) if stamp_ns is None else stamp_ns
        msg = voltages_to_joint_state(u, stamp, names)
        self.pub.publish(msg)
        return stamp

    def stream(self, u, seconds):
        """Publish fresh commands ``u`` at 50 Hz for ``seconds``; monotonic ns of the last."""
        deadline = time.monotonic() + seconds
        last = None
        while time.monotonic() < deadline:
            last = time.monotonic_ns()
            self.command(u)
            self.probe.spin_for(COMMAND_PERIOD)
        return last

    def counters(self, **at_least):
        """Spin until a diagnostics report has every counter >= ``at_least``; return it."""
        def reached():
            return self.diagnostics and all(int(self.diagnostics[-1][f'rejected_{k}']) >= v
                                            for k, v in at_least.items())
        self.probe.spin_until(reached, 5, f'guard counters {at_least}')
        return self.diagnostics[-1]

    def stop(self):
        """Stop the guard (SIGINT) and the driver; return the guard's exit code."""
        code = stop_nodes([self.guard])[0]
        self.driver.send_signal(signal.SIGINT)
        self.driver.wait(10)
        self.driver.log_file.close()
        return code


@pytest.fixture(scope='module')
def ros(tmp_path_factory):
    """Yield the environment and the test's node of this file (one domain)."""
    tmp = tmp_path_factory.mktemp('command_guard')
    env = make_ros_env(tmp / 'ros_log')
    try:
        with ProbeNode(env) as probe:
            yield env, probe, tmp
    finally:
        release_domain(env['ROS_DOMAIN_ID'])


@pytest.fixture(scope='module')
def rig(ros):
    """Start a guard + driver for follower_1."""
    env, probe, tmp = ros
    rig = Rig(probe, 'follower_1', env, tmp)
    try:
        yield rig
    finally:
        assert rig.stop() == 0


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_a_burst_of_stale_or_reordered_commands_never_reaches_the_driver(rig):
    rig.stream([1.0, 1.0], 0.3)
    before = rig.counters()
    start, wall_start = time.monotonic_ns(), time.time()
    n_stale, n_reordered = 20, 5
    last_good = rig.command([1.0, 1.0])
    rig.probe.spin_for(0.005)
    for k in range(n_reordered):   # fresh enough, but older than one already accepted
        rig.command([15.0, 15.0], stamp_ns=last_good - (k + 1) * MS)
    rig.probe.spin_for(0.005)
    for k in range(n_stale):   # what a Wi-Fi stall hands over at once, in chunks of 5 so
        rig.command([20.0, -20.0], age=0.3 - k * 1e-3)   # that the guard's keep-last-10
        if k % 5 == 4:                                   # reader loses none (counted)
            rig.probe.spin_for(0.005)
    last = rig.stream([1.0, 1.0], 0.3)
    wall_last = time.time()   # the time-out after the last command comes >= 0.1 s later
    rig.probe.spin_for(0.1)
    got = rig.received()
    window = got[got[:, 0] >= start]
    assert len(window) > 30
    assert np.abs(window[:, 1:]).max() <= 1.0   # never 20, 15, nor on the way to them
    # held through the burst: no dip while the commands went on, unless the guard timed
    # out by its own clock (this process, the follower here, stalled for command_timeout
    # on a loaded machine: then zero as promised)
    held = window[window[:, 0] < last][:, 1:]
    if not log_lines(output_of(rig.guard), ('command time-out',), wall_start, wall_last):
        assert np.all(held == 1.0)
    else:
        print('\nstale burst: the guard timed out (this process stalled): '
              f'{(held != 1.0).any(axis=1).sum()} of {len(held)} driver values below 1.0')
        assert np.all((held >= 0.0) & (held <= 1.0))
    report = rig.counters(stale=int(before['rejected_stale']) + 1)
    stale = int(report['rejected_stale']) - int(before['rejected_stale'])
    reordered = int(report['rejected_out_of_order']) - int(before['rejected_out_of_order'])
    print(f'\nstale burst: {stale} of {n_stale} stale and {reordered} of {n_reordered} '
          'reordered commands rejected by the guard, none reached the driver')
    assert stale >= 15 and reordered >= 3   # best effort: a lost one is not an error


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_bad_commands_never_reach_the_driver(rig):
    rig.stream([2.0, 2.0], 0.2)
    before = rig.counters()
    rig.stream([2.0, 2.0], 0.1)
    start = time.monotonic_ns()
    nan = float('nan')
    bad = [lambda: rig.command([nan, 2.0]),
           lambda: rig.command([2.0, float('inf')]),
           lambda: rig.command([30.0, 30.0], names=('left_wheel_joint', 'right_wheel_joint')),
           lambda: rig.command([30.0, 30.0], names=('wheel_a', 'wheel_b')),
           lambda: rig.pub.publish(JointState(name=list(WHEEL_JOINTS), effort=[30.0])),
           lambda: rig.command([30.0, 30.0], age=-5.0)]   # 5 s in the future
    for send in bad:
        send()
        last = rig.stream([2.0, 2.0], 0.1)
    rig.probe.spin_for(0.1)
    got = rig.received()
    window = got[got[:, 0] >= start]
    assert np.all(np.isfinite(window[:, 1:]))
    assert window[:, 1:].min() >= 0.0 and window[:, 1:].max() <= 2.0
    assert window[window[:, 0] < last][-1, 1:].tolist() == [2.0, 2.0]
    rig.counters(non_finite=int(before['rejected_non_finite']) + 2,
                 malformed=int(before['rejected_malformed']) + 3,
                 future=int(before['rejected_future']) + 1)
    assert 'command rejected (non_finite)' in output_of(rig.guard)


@pytest.mark.ros
@pytest.mark.timeout(90)
def test_when_commands_stop_the_driver_gets_zero_within_the_time_out_and_one_period(rig):
    latencies, own = [], []
    for _ in range(5):
        last = rig.stream([2.0, 2.0], 0.4)

        def after():   # what the driver received after the last command was sent
            got = rig.received()
            return got[got[:, 0] > last]

        def zeros():
            got = after()
            return got[np.all(got[:, 1:] == 0.0, axis=1)]
        # how soon is the guard's promise (its log, below); how late this process and
        # the driver are scheduled is not
        rig.probe.spin_until(lambda: len(zeros()), 5, 'a zero at the driver')
        first = zeros()[0, 0]
        latency = (first - last) * 1e-9
        latencies.append(latency)
        # the guard never zeroes early, and nothing but 2.0 or zero reaches the driver
        assert latency >= TIMEOUT - 1e-3
        assert set(map(tuple, after()[:, 1:].tolist())) <= {(2.0, 2.0), (0.0, 0.0)}
        # while timed out, zeros keep coming at the guard's rate (a stream for the
        # driver): at least half of them in 0.5 s of the driver's clock
        rig.probe.spin_until(lambda: after()[-1, 0] > first + 0.5e9, 5, 'zeros for 0.5 s')
        got = after()
        tail = got[got[:, 0] > first]
        assert np.all(tail[:, 1:] == 0.0)
        assert (tail[:, 0] <= first + 0.5e9).sum() >= 0.5 * RATE * 0.5
    own = [float(x) for x in TIMEOUT_LINE.findall(output_of(rig.guard))][-5:]
    print(f'\ntime-out: driver saw zero {", ".join(f"{x * 1e3:.1f}" for x in latencies)} ms '
          f'after the last command was sent (command_timeout {TIMEOUT * 1e3:g} ms, period '
          f'{PERIOD * 1e3:g} ms); the guard zeroed after {", ".join(f"{x:.1f}" for x in own)}'
          ' ms of silence by its own clock')
    assert len(own) == 5
    # the guard's own promise, by its clock: zero once no command was accepted for
    # command_timeout, at its next tick (the allowance: its own wake-up on this machine);
    # end to end (printed) adds this process's sending and two DDS deliveries
    assert min(own) >= TIMEOUT * 1e3 and max(own) <= (TIMEOUT + PERIOD + SLACK) * 1e3


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_sigterm_to_the_guard_leaves_zero_at_the_driver(ros):
    env, probe, tmp = ros
    rig = Rig(probe, 'follower_2', env, tmp)
    try:
        rig.stream([3.0, -3.0], 0.3)
        signalled = time.monotonic_ns()
        rig.guard.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 10
        while rig.guard.poll() is None and time.monotonic() < deadline:
            rig.command([3.0, -3.0])   # the follower keeps commanding
            probe.spin_for(COMMAND_PERIOD)
        assert rig.guard.poll() == 0
        probe.spin_for(0.3)
        got = rig.received()
        assert got[-1, 1:].tolist() == [0.0, 0.0]
        # it was driving when it was stopped: the zero is the exit's, not a time-out
        assert got[-2, 1:].tolist() == [3.0, -3.0]
        print(f'\nSIGTERM: last driver value [0, 0], received '
              f'{(got[-1, 0] - signalled) * 1e-6:.1f} ms after the signal')
        assert 'signal SIGTERM, exiting' in output_of(rig.guard)
    finally:
        rig.stop()


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_an_invalid_parameter_refuses_the_start_naming_it(ros):
    env, _probe, tmp = ros
    for args, name in ((['-p', 'slew_rate:=0.0'], 'slew_rate'),
                       (['-p', "joint_names:=['only_one']"], 'joint_names'),
                       (['-p', 'input:=both'], 'input'),
                       (['-p', 'voltage_limit:=100.0'], 'voltage_limit')):
        proc = start_node('command_guard', ['-r', '__ns:=/follower_9', *args], env, tmp,
                          tag=f'bad_{name}')
        assert proc.wait(30) == 2
        proc.log_file.close()
        assert name in proc.log_path.read_text()


# -- the follower's stamped output ----------------------------------------------
@pytest.mark.ros
@pytest.mark.timeout(90)
def test_the_follower_publishes_its_voltages_stamped_with_the_pose_it_answers(ros):
    env, probe, tmp = ros
    robot = 'follower_3'
    proc = start_node('follower_controller', ['-r', f'__ns:=/{robot}', *params_files(1)],
                      env, tmp, tag='follower')
    try:
        follower = FollowerDriver(probe, robot, 'wheel_voltages_stamped', states=False,
                                  diagnostics=False, stamped=True)
        stamped = follower.stamped
        sent = follower.steps(60, period=COMMAND_PERIOD, settle=0.0)
        probe.spin_until(lambda: len(stamped) >= 20, 10, 'stamped voltages')
        answers = [m for m in stamped if time_to_ns(m.header.stamp) in set(sent)]
        assert len(answers) >= 20
        assert any(np.abs(m.effort).max() > 1e-3 for m in answers)   # controlled, not zeros
        for msg in stamped:
            assert list(msg.name) == list(WHEEL_JOINTS) and msg.header.frame_id == ''
            assert len(msg.position) == 0 and len(msg.velocity) == 0
        # poses stop: the watchdog's zero is stamped with the node clock, after the last pose
        count = len(stamped)
        probe.spin_until(lambda: any(time_to_ns(m.header.stamp) > sent[-1] + 400 * MS
                                     for m in stamped[count:]), 5, 'the watchdog zero')
        late = [m for m in stamped[count:] if time_to_ns(m.header.stamp) > sent[-1]]
        assert late and all(list(m.effort) == [0.0, 0.0] for m in late)
        # every stamped command carries the voltages of wheel_voltages, one for one (both
        # reliable, published together; stamped only once the test's reader matched),
        # the exit's zero included
        assert stop_nodes([proc])[0] == 0
        probe.spin_for(0.3)
        assert list(stamped[-1].effort) == [0.0, 0.0]
        n, voltages = len(stamped), [list(u) for u in follower.voltages]
        assert n <= len(voltages)
        assert [list(m.effort) for m in stamped] == voltages[len(voltages) - n:]
    finally:
        assert stop_nodes([proc])[0] == 0
