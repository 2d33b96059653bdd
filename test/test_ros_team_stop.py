"""
Issue #19 over DDS: every stop path of a real-time team ends at zero volts and stays there.

One team, run once (module fixture), in real time on this machine: the plant simulator
(it drives each robot with ``/<r>/motor_voltages``, what the robot's ``command_guard``
lets through), the leader (paused), two disarmed followers, one ``command_guard`` per
robot between the follower's ``wheel_voltages_stamped`` and the "motors", the
``team_guard`` (arena, minimum distance, tilt/height, follower silence, heartbeat
0.5 s), and the test's node, which sends the operator heartbeat and records every
motor command and every ``/team/estop`` sample.  The operator works only through the
``wmr-formation`` subcommands (``arm``, ``start``, ``status``, ``stop``), as a lab
would without the ``ros2`` CLI.

Each phase arms the team, starts the leader, lets it drive 2.5 s, injects one fault
and holds 1.5 s:

disarm_one  follower_1's ``~/disarm``: the leader pauses (a stopped robot is an obstacle);
team_stop   ``/team/stop`` (the one service; a lab's e-stop node would call it);
cli_stop    ``wmr-formation stop`` (a fresh process: its discovery time is printed);
heartbeat   the test stops its heartbeat (the guard's heartbeat_timeout is 0.5 s);
violation   a pose of follower_1 at z = 1 m (a lifted or swapped rigid body; the
            follower ignores z, the guard does not);
crash       follower_2 is killed (SIGKILL); the guard misses its commands, its robot's
            command guard times out; the follower is restarted (disarmed);
leader      the leader is killed and restarted: the followers fail safe on the
            reference time-out and disarm (a restarted leader never drives them).

Checked per phase: the motors of every robot are at zero within ``ZERO_BOUND`` of the
moment the stop was decided (the team_guard's ``team stop:`` log line, the follower's
``disarmed:`` line, the kill of a follower or the leader plus its time-out) and stay at
zero through the hold; the followers are disarmed (``wmr-formation status``) and the
leader is paused or held; ``wmr-formation start`` is refused while the stop is latched.
"The motors" are what the simulator applied, from its record (its clock): when this
process receives a message is not part of any measurement.  The measured latencies are
printed (the closing note of issue #19 quotes them); the bound is two control periods
plus the nodes' scheduling on a loaded 2-core machine (a stop is a wall-clock promise).
"""

import os
import re
import signal
import subprocess
import sys
import time

from conftest import make_ros_env, release_domain
from geometry_msgs.msg import PoseStamped
import numpy as np
import pytest
from ros_test_utils import log_lines, params_files, ProbeNode, start_node, stop_nodes
from std_msgs.msg import Bool, Empty, Float64MultiArray
from std_srvs.srv import Trigger

from wmr_formation_ros.interface import contract
from wmr_formation_ros.ros import qos

# the real-time tier (issue #20): wall-clock DDS timing, `make test-realtime`
pytestmark = pytest.mark.realtime

ROBOTS = ('follower_1', 'follower_2')
TEAM = ','.join(ROBOTS)
PERIOD = 0.02          # s, control period of Scenario 1
SLACK = 0.1            # s of scheduling slack (2 cores, 8 processes)
ZERO_BOUND = 2 * PERIOD + SLACK
COMMAND_TIMEOUT = 0.1  # s, command_guard
REFERENCE_TIMEOUT = 0.5
DRIVE, HOLD = 2.5, 1.5


def _team_file(tmp):
    path = tmp / 'team.yaml'
    path.write_text(
        '/**:\n  ros__parameters:\n    robots: [follower_1, follower_2]\n'
        '    arena.x: [-30.0, 30.0]\n    arena.y: [-30.0, 30.0]\n'
        '    guard.min_distance: 0.2\n    heartbeat_timeout: 0.5\n')
    return path


class Team:
    """The processes, the test's node and what it recorded."""

    def __init__(self, tmp):
        self.tmp = tmp
        self.env = make_ros_env(tmp / 'ros_log')
        self.files = [*params_files(1, armed=False), '--params-file', str(_team_file(tmp))]
        self.record = tmp / 'record.npz'   # what the simulator applied to the motors, when
        self.procs = {}
        self.motor = {r: [] for r in ROBOTS}     # (monotonic, [u_r, u_l]) at the motors
        self.estop = []                          # (monotonic, bool)
        self.poses = {}
        self.heartbeat = True

    def start(self, name, exe, args, **kwargs):
        self.procs[name] = start_node(exe, args, self.env, self.tmp, tag=name, **kwargs)
        return self.procs[name]

    def follower(self, robot, tag=None):
        # a restarted follower starts niced: on robots it has its own computer; here its
        # start-up (~1.5 s of CPU) once delayed the crashed robot's command guard by 1 s
        return self.start(tag or robot, 'follower_controller',
                          ['-r', f'__ns:=/{robot}', *self.files], nice=10 if tag else 0)

    def leader(self, tag='leader'):
        return self.start(tag, 'virtual_leader', [*self.files, '-p', 'autostart:=false'])


@pytest.fixture(scope='module')
def team(tmp_path_factory):
    """Run every phase once; return the recorded phases."""
    tmp = tmp_path_factory.mktemp('team_stop')
    t = Team(tmp)
    remaps = [a for r in ROBOTS for a in ('-r', f'/{r}/wheel_voltages:=/{r}/motor_voltages')]
    t.start('sim', 'plant_simulator', [*t.files, '-p', 'duration:=0.0',
                                       '-p', f'record_path:={t.record}', *remaps])
    for robot in ROBOTS:
        t.follower(robot)
        t.start(f'guard_{robot}', 'command_guard',
                ['-r', f'__ns:=/{robot}', '-p', f'command_timeout:={COMMAND_TIMEOUT}'])
    t.start('team_guard', 'team_guard', t.files)
    t.leader()
    phases = {}
    try:
        with ProbeNode(t.env) as probe:
            node = probe.node
            for r in ROBOTS:
                node.create_subscription(
                    Float64MultiArray, f'/{r}/motor_voltages',
                    lambda m, r=r: t.motor[r].append((time.monotonic(), np.array(m.data))),
                    qos.VOLTAGES)
                node.create_subscription(
                    PoseStamped, f'/{r}/pose',
                    lambda m, r=r: t.poses.__setitem__(r, m), qos.POSE)
            node.create_subscription(Bool, contract.TEAM_ESTOP.name,
                                     lambda m: t.estop.append((time.monotonic(), m.data)),
                                     qos.of(contract.TEAM_ESTOP))
            heartbeat = node.create_publisher(Empty, contract.TEAM_HEARTBEAT.name,
                                              qos.of(contract.TEAM_HEARTBEAT))
            fake_pose = node.create_publisher(PoseStamped, '/follower_1/pose', qos.POSE)
            last_beat = [0.0]

            def spin(seconds):
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    probe.executor.spin_once(timeout_sec=0.005)
                    if t.heartbeat and time.monotonic() - last_beat[0] >= 0.1:
                        heartbeat.publish(Empty())
                        last_beat[0] = time.monotonic()

            def cli(*args):
                # the CLI is a separate process: keep the heartbeat going meanwhile
                proc = subprocess.Popen(
                    [sys.executable, '-m', 'wmr_formation_ros.cli', *args, '--domain-id',
                     t.env['ROS_DOMAIN_ID']], env=t.env, stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT, text=True)
                while proc.poll() is None:
                    spin(0.05)
                return proc.returncode, proc.stdout.read()

            spin(0.1)
            probe.spin_until(lambda: all(r in t.poses for r in ROBOTS)
                             and t.estop, 60, 'poses and the team stop latch')
            assert t.estop[-1][1] is True   # the guard starts stopped

            def phase(name, inject):
                # the team may need a moment after the previous phase (a restarted node)
                deadline = time.monotonic() + 40
                while True:
                    code, out = cli('arm', '--timeout', '15', '--robots', TEAM)
                    if code == 0:
                        break
                    assert time.monotonic() < deadline, out
                    spin(1.0)
                code, out = cli('start')
                assert code == 0, out
                spin(DRIVE)
                moving = {r: np.abs(np.array([u for _, u in t.motor[r][-20:]])).max()
                          for r in ROBOTS}
                n_estop = len(t.estop)
                t_inject, wall_inject = time.monotonic(), time.time()
                events = inject() or {}
                spin(HOLD)
                code, status = cli('status', '--robots', TEAM)
                refused = cli('start')
                phases[name] = {'t_inject': t_inject, 'wall_inject': wall_inject,
                                'events': events, 'moving': moving,
                                'estops': t.estop[n_estop:], 'status': status,
                                'start_refused': refused}
                print(f'{name}: status\n{status}')

            def call(client, timeout=10.0):
                # a service call (re-sent each second) that keeps the operator's heartbeat
                # going: ProbeNode.call would not, and a slow answer stopped the team
                deadline = time.monotonic() + timeout
                while not client.service_is_ready():
                    assert time.monotonic() < deadline, f'no service {client.srv_name}'
                    spin(0.02)
                while True:
                    future = client.call_async(Trigger.Request())
                    resend = min(time.monotonic() + 1.0, deadline)
                    while not future.done() and time.monotonic() < resend:
                        spin(0.005)
                    if future.done():
                        return future.result()
                    assert time.monotonic() < deadline, f'no answer of {client.srv_name}'

            stop_client = node.create_client(Trigger, contract.TEAM_STOP_SERVICE)

            disarm_client = node.create_client(Trigger, '/follower_1/follower_controller/disarm')

            def disarm_one():   # one robot stops: the leader must not drive on
                answer = call(disarm_client)
                assert answer.success, answer.message

            def team_stop():   # the one service (a lab's e-stop node calls it)
                answer = call(stop_client)
                assert answer.success, answer.message

            def cli_stop():    # the operator's command: a process, discovery included
                started = time.time()
                code, out = cli('stop', '--robots', TEAM)
                assert code == 0, out
                return {'wall_started': started, 'wall_returned': time.time(), 'output': out}

            def heartbeat_loss():
                t.heartbeat = False
                spin(1.0)
                t.heartbeat = True

            def violation():
                # The pose topic is best effort (sensor data): one message may be lost, and
                # was, under a 2-core busy load (stress run 4 of 2026-12-17 at f9a9a1e: the
                # guard never saw it).  So the bad pose is re-sent, re-stamped, every 50 ms
                # until the latch is heard (at most 2 s); the stop is timed from the
                # guard's own log line, not from this send.
                deadline, heard = time.monotonic() + 2.0, len(t.estop)
                while time.monotonic() < deadline and not any(s for _, s in t.estop[heard:]):
                    pose = t.poses['follower_1']
                    msg = PoseStamped()
                    msg.header.frame_id = pose.header.frame_id
                    # stamped now: newer than every pose the guard has (this process may
                    # receive the simulator's poses late)
                    now = time.time_ns()
                    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now,
                                                                            1_000_000_000)
                    msg.pose.position.x = pose.pose.position.x
                    msg.pose.position.y = pose.pose.position.y
                    msg.pose.position.z = 1.0
                    msg.pose.orientation = pose.pose.orientation
                    fake_pose.publish(msg)
                    spin(0.05)

            def crash():
                os.kill(t.procs['follower_2'].pid, signal.SIGKILL)
                killed = time.monotonic()
                wall_killed = time.time()   # a moment after the kill
                spin(1.0)
                t.follower('follower_2', tag='follower_2_restarted')
                return {'killed': killed, 'wall_killed': wall_killed}

            def leader_restart():
                os.kill(t.procs['leader'].pid, signal.SIGKILL)
                killed = time.monotonic()
                wall_killed = time.time()   # a moment after the kill
                spin(1.0)
                t.leader(tag='leader_restarted')
                spin(3.0)   # up again: its reference is back, the followers stay disarmed
                return {'killed': killed, 'wall_killed': wall_killed}

            for name, inject in (('disarm_one', disarm_one), ('team_stop', team_stop),
                                 ('cli_stop', cli_stop),
                                 ('heartbeat', heartbeat_loss),
                                 ('violation', violation), ('crash', crash),
                                 ('leader', leader_restart)):
                phase(name, inject)
            spin(0.5)
    finally:
        codes = stop_nodes(list(t.procs.values()))
        logs = {name: p.log_path.read_text() for name, p in t.procs.items()}
        release_domain(t.env['ROS_DOMAIN_ID'])
    t.phases, t.codes, t.logs = phases, codes, logs
    with np.load(t.record) as record:   # saved by the simulator when it was stopped
        t.stamps, t.u = record['stamp_ns'] * 1e-9, record['u']
    return t


def _applied(team, robot):
    """
    ``(wall s, (K, 2) volts)`` the simulator applied to a robot's motors (its record).

    Record row k holds the voltages the simulator took at its next tick (row k + 1's
    stamp) for the period before it: the time a command reached the motors, by the
    simulator's clock, whatever this process was doing.
    """
    return team.stamps[1:], team.u[:-1, ROBOTS.index(robot)]


def _zero_latency(team, robot, since, hold):
    """Return the s from ``since`` (wall) until the motors are at zero for good (``hold``)."""
    at, u = _applied(team, robot)
    inside = (at >= since) & (at <= since + hold)
    at, u = at[inside], u[inside]
    assert len(at), 'no motor command after the event'
    nonzero = np.flatnonzero(np.any(u != 0.0, axis=1))
    if not len(nonzero):
        return at[0] - since
    last = nonzero[-1]
    assert last + 1 < len(at), 'the motors were still driven at the end of the hold'
    return at[last + 1] - since


def _stop_time(team, phase, until=None):
    """Return when the team_guard decided the phase's stop (wall s: its log line)."""
    assert any(stopped for _ts, stopped in phase['estops']), \
        'the team guard did not latch the stop'
    lines = log_lines(team.logs['team_guard'], ('team stop:',), phase['wall_inject'],
                      phase['wall_inject'] + HOLD if until is None else until)
    assert lines, team.logs['team_guard']
    return lines[0][0]


@pytest.mark.ros
@pytest.mark.timeout(400)
@pytest.mark.parametrize('name', ['team_stop', 'heartbeat', 'violation'])
def test_a_team_stop_zeroes_every_motor_within_two_periods(team, name):
    phase = team.phases[name]
    assert all(v > 0.1 for v in phase['moving'].values()), phase['moving']  # it was driving
    stop = _stop_time(team, phase)
    for robot in ROBOTS:
        latency = _zero_latency(team, robot, stop, HOLD)
        print(f'{name} {robot}: motors at zero {latency * 1e3:.1f} ms after the team stop')
        assert latency <= ZERO_BOUND, (robot, latency)
    _assert_stays_stopped(team, phase, stop)


def _assert_motionless(team, robot, since, until):
    """Assert that the motors of ``robot`` are at zero from ``since`` through ``until``."""
    at, u = _applied(team, robot)
    late = u[(at > since) & (at <= until)]
    assert len(late) and not late.any(), robot


def _status_line(phase, name):
    """Return the ``wmr-formation status`` line of ``name`` in a phase."""
    return next(line for line in phase['status'].splitlines() if line.startswith(name))


def _assert_stays_stopped(team, phase, stop):
    for robot in ROBOTS:   # no motion until armed
        _assert_motionless(team, robot, stop + ZERO_BOUND, phase['wall_inject'] + HOLD)
        assert 'armed=false' in _status_line(phase, robot)
    code, out = phase['start_refused']
    assert code != 0 and 'team stop is active' in out, out


@pytest.mark.ros
@pytest.mark.timeout(400)
def test_the_leader_pauses_when_one_follower_stops(team):
    phase = team.phases['disarm_one']
    leader = _status_line(phase, 'virtual_leader')
    assert 'paused' in leader and 'follower_1 stopped' in leader, leader
    assert 'paused: follower_1 stopped' in team.logs['leader']
    disarmed = log_lines(team.logs['follower_1'], ('disarmed:',), phase['wall_inject'],
                         phase['wall_inject'] + HOLD)   # when it did, by its clock
    assert disarmed, team.logs['follower_1']
    _assert_motionless(team, 'follower_1', disarmed[0][0] + ZERO_BOUND,
                       phase['wall_inject'] + HOLD)


@pytest.mark.ros
@pytest.mark.timeout(400)
def test_wmr_formation_stop_stops_the_team(team):
    phase = team.phases['cli_stop']
    assert all(v > 0.1 for v in phase['moving'].values()), phase['moving']
    started = phase['events']['wall_started']
    for robot in ROBOTS:
        # a fresh process: its start and DDS discovery come first (printed, not bounded)
        latency = _zero_latency(team, robot, started, HOLD + 3.0)
        print(f'cli_stop {robot}: motors at zero {latency * 1e3:.0f} ms after '
              '`wmr-formation stop` was started')
    assert re.search(r'follower_1: (already )?disarmed', phase['events']['output'])
    returned = phase['events']['wall_returned']
    stop = _stop_time(team, phase, until=returned + HOLD)   # the process started first
    for robot in ROBOTS:   # from the stop through the command's end and the hold: no motion
        _assert_motionless(team, robot, stop + ZERO_BOUND, returned + HOLD)
        line = _status_line(phase, robot)
        assert 'armed=false' in line and 'team_stop=true' in line, line
    code, out = phase['start_refused']
    assert code != 0 and 'team stop is active' in out, out


@pytest.mark.ros
@pytest.mark.timeout(400)
def test_a_crashed_follower_stops_the_team_and_its_own_motors(team):
    phase = team.phases['crash']
    killed = phase['events']['wall_killed']
    own = _zero_latency(team, 'follower_2', killed, HOLD)
    print(f'crash follower_2: motors at zero {own * 1e3:.1f} ms after SIGKILL')
    assert own <= COMMAND_TIMEOUT + ZERO_BOUND
    stop = _stop_time(team, phase)
    assert 'follower_2' in team.logs['team_guard']
    latency = _zero_latency(team, 'follower_1', stop, HOLD)
    print(f'crash follower_1: motors at zero {latency * 1e3:.1f} ms after the team stop')
    assert latency <= ZERO_BOUND
    _assert_stays_stopped(team, phase, stop)


@pytest.mark.ros
@pytest.mark.timeout(400)
def test_a_restarted_leader_disarms_every_follower(team):
    phase = team.phases['leader']
    killed = phase['events']['wall_killed']
    for robot in ROBOTS:
        latency = _zero_latency(team, robot, killed, HOLD + 4.0)
        print(f'leader {robot}: motors at zero {latency * 1e3:.1f} ms after the leader died')
        assert latency <= REFERENCE_TIMEOUT + ZERO_BOUND
        _assert_motionless(team, robot, killed + REFERENCE_TIMEOUT + ZERO_BOUND,
                           phase['wall_inject'] + 4 + HOLD)   # nothing drives again
        assert 'armed=false' in _status_line(phase, robot)
    assert 'disarmed' in team.logs['follower_1']


@pytest.mark.ros
@pytest.mark.timeout(400)
def test_no_process_failed(team):
    assert all(code in (0, None, -signal.SIGINT, -signal.SIGKILL) for code in team.codes), \
        team.codes
