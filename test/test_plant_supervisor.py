"""The plant simulator's decisions without ROS (supervision/plant_supervisor.py, issue #20)."""

import math

import pytest
from wmr_formation_ros.supervision.lockstep import LockstepStepper, STALLED
from wmr_formation_ros.supervision.plant_supervisor import (CommandHold, Connection,
                                                            LockstepStart, speed_line,
                                                            stall_report, Start)

MS = 1_000_000
ROBOTS = ['robot_1', 'robot_2']


def hold(timeout_s=0.5):
    return CommandHold(ROBOTS, limit=12.0, timeout_s=timeout_s)


def test_a_valid_command_is_clamped_and_held_until_the_next():
    h = hold()
    assert h.command(0, [3.0, -30.0], now_ns=0) is None
    assert h.u.tolist() == [[3.0, -12.0], [0.0, 0.0]]   # clamped; robot 2 zero until its first
    assert h.command(1, [1.0, 2.0]) is None             # lockstep: no time given
    assert h.u[1].tolist() == [1.0, 2.0] and h.last_ns == [0, None]


@pytest.mark.parametrize('data, reason', [
    ([1.0, 2.0, 3.0], 'wheel_voltages: expected 2 values, got 3'),
    ([1.0], 'wheel_voltages: expected 2 values, got 1'),
    ([math.nan, 1.0], 'wheel_voltages: non-finite value [nan, 1.0]'),
    ([1.0, math.inf], 'wheel_voltages: non-finite value [1.0, inf]'),
])
def test_a_malformed_command_is_rejected_and_the_robot_brakes(data, reason):
    h = hold()
    h.command(0, [5.0, 5.0], now_ns=0)
    assert h.command(0, data, now_ns=10 * MS) == reason
    assert h.u[0].tolist() == [0.0, 0.0]      # braking, not the old command, not the bad values
    assert h.last_ns[0] == 0                  # the time-out still runs from the last valid one


def test_rejections_are_warned_once_per_burst_then_throttled():
    h = CommandHold(ROBOTS, 12.0, 0.5, throttle_s=1.0)
    reason = h.command(1, [math.nan, 0.0])
    assert h.rejection_warning(1, reason, 0) == \
        'robot_2: wheel_voltages: non-finite value [nan, 0.0]; braking (zero voltages)'
    assert h.rejection_warning(1, reason, 500 * MS) is None     # the same burst
    assert h.rejection_warning(1, reason, 1_000 * MS) is not None   # throttled, not silent
    h.command(1, [0.0, 0.0])                                      # the burst ends
    assert h.rejection_warning(1, reason, 1_100 * MS) is not None   # a new burst: at once


def test_a_robot_without_commands_for_the_time_out_brakes_once_and_resumes_on_a_valid_one():
    h = hold(timeout_s=0.5)
    h.command(0, [4.0, 4.0], now_ns=0)
    h.command(1, [2.0, 2.0], now_ns=400 * MS)
    assert h.expire(500 * MS) == []                                # exactly the time-out: holds
    assert h.expire(501 * MS) == ['robot_1: no voltage command for 0.501 s '
                                  '(command_timeout 0.5 s); braking']
    assert h.u.tolist() == [[0.0, 0.0], [2.0, 2.0]] and h.braking == [True, False]
    assert h.expire(2_000 * MS) == ['robot_2: no voltage command for 1.600 s '
                                    '(command_timeout 0.5 s); braking']   # robot 1 not again
    assert h.command(0, [1.0, -1.0], now_ns=2_100 * MS) is None   # a valid command resumes
    assert h.u[0].tolist() == [1.0, -1.0] and h.braking == [False, True]
    assert h.expire(2_600 * MS) == []
    assert len(h.expire(2_601 * MS)) == 1                          # and times out again


def test_a_rejected_command_does_not_resume_a_braking_robot():
    h = hold(timeout_s=0.5)
    h.command(0, [4.0, 4.0], now_ns=0)
    h.expire(600 * MS)
    h.command(0, [4.0, 4.0, 4.0], now_ns=700 * MS)
    assert h.braking[0] and h.u[0].tolist() == [0.0, 0.0] and h.expire(800 * MS) == []


def test_without_times_there_is_no_time_out_and_a_robot_never_heard_of_never_expires():
    h = hold()
    h.command(0, [4.0, 4.0])               # lockstep: the time-out does not apply
    assert h.expire(10 ** 12) == [] and h.u[0].tolist() == [4.0, 4.0]


@pytest.mark.parametrize('timeout', [0.0, -1.0])
def test_the_time_out_must_be_positive(timeout):
    with pytest.raises(ValueError, match="'command_timeout' must be positive"):
        hold(timeout)


def connection(poses=(True, True), commands=(True, True), leader=True):
    return Connection(tuple(poses), tuple(commands), leader)


def test_the_team_is_connected_when_every_follower_and_the_leader_are():
    assert connection().complete
    assert not connection(poses=(True, False)).complete
    assert not connection(commands=(False, True)).complete
    assert not connection(leader=False).complete
    assert connection(poses=(True, False)).unconnected() == [1]
    assert connection(commands=(False, True)).unconnected() == [0]
    assert connection(leader=False).unconnected() == [0, 1]   # without the leader: everyone


def starter(autostart=True, give_up_s=2.0):
    stepper = LockstepStepper(2, 20 * MS, 0, 5_000 * MS, give_up_ns=int(give_up_s * 1e9))
    return LockstepStart(stepper, autostart)


def test_step_0_waits_for_a_start_request_and_for_the_whole_team():
    asked = []

    def seen():
        asked.append(1)
        return connection(poses=(True, False)) if len(asked) == 1 else connection()

    s = starter(autostart=False)
    assert s.check(0, seen) is Start.WAIT and not asked   # the graph is not even looked at
    assert s.request() == 'starting when connected'
    assert s.check(10 * MS, seen) is Start.CONNECTING
    assert s.check(20 * MS, seen) is Start.GO and s.started
    assert s.check(30 * MS, seen) is Start.WAIT            # once
    assert s.request() == 'already running'


def test_a_team_that_does_not_connect_within_give_up_ends_the_run():
    s = starter(give_up_s=2.0)
    assert s.check(1_000 * MS, lambda: connection(leader=False)) is Start.CONNECTING
    assert s.check(2_999 * MS, lambda: connection(leader=False)) is Start.CONNECTING
    assert s.check(3_000 * MS, lambda: connection(leader=False)) is Start.GIVE_UP
    never = starter(give_up_s=0.0)                          # 0: wait for ever
    assert never.check(10 ** 15, lambda: connection(leader=False)) is Start.CONNECTING


def test_the_give_up_line_names_the_silent_and_what_each_lacks():
    stepper = LockstepStepper(2, 20 * MS, 0, 5_000 * MS, give_up_ns=30_000 * MS)
    stepper.k = 7
    seen = connection(poses=(True, True), commands=(True, False))
    line = stall_report(ROBOTS, [1], seen, {}, stepper)
    assert line.startswith(f'{STALLED} at step 7 (t = 0.14 s) within lockstep_give_up = 30 s')
    assert '1 of 2 followers silent: robot_2: no command path' in line
    line = stall_report(ROBOTS, [0, 1], connection(), {'robot_1': {'reference_publishers': '0'}},
                        stepper, starting=True)
    assert 'before step 0: the team did not connect' in line
    assert 'robot_1: no reference (its /leader/reference' in line
    assert 'robot_2: no reference or no pose (matched, but no diagnostics' in line
    line = stall_report(ROBOTS, [0, 1], connection(leader=False), {}, stepper, starting=True)
    assert 'robot_1, robot_2: no clock, no reference' in line


def test_the_speed_line_of_a_lockstep_run():
    assert speed_line(500, 20 * MS, 2.5) == ('lockstep speed: 500 steps (10.00 s simulated) in '
                                             '2.500 s wall, 5.000 ms per step, 4.00 x real time')
    assert speed_line(0, 20 * MS, 2.5) is None and speed_line(10, 20 * MS, None) is None
