"""
The follower's one state without DDS (issue #20): every transition of its table.

First the transitions of :mod:`wmr_formation_ros.supervision.follower_state` as pure
functions, then each event of the supervisor that drives one (good and bad inputs,
time-outs, two leaders, waiting for a neighbour, arm, disarm, team stop, resume
window, leader restart, fault).  Stamps and clocks are integer nanoseconds chosen by
the test (as in test_follower_supervisor.py).
"""

import math

import numpy as np
import pytest

from wmr_formation_ros.core.leader import Reference
from wmr_formation_ros.core.safety import SafetyOptions
from wmr_formation_ros.core.timing import to_s
from wmr_formation_ros.interface.diagnostics import Mode
from wmr_formation_ros.supervision import follower_state as fs
from wmr_formation_ros.supervision.follower_state import Authority, FollowerState, Inputs
from wmr_formation_ros.supervision.log_lines import LogLevel
from wmr_formation_ros.supervision.neighbours import Neighbours
from wmr_formation_ros.supervision.supervisor import Action, FollowerSupervisor, SafetyLimits

MS = 1_000_000
T0 = 1_000_000 * MS
PERIOD = 20 * MS
LIMITS = SafetyLimits(pose_timeout_ns=500 * MS, reference_timeout_ns=500 * MS,
                      max_future_ns=250 * MS, period_ns=PERIOD, ramp_ns=100 * MS,
                      reference_jump_m=0.05, reapproach_speed=0.5,
                      resume_window_ns=1000 * MS)
POSE = np.array([-1.0, 1.0, 0.1])

DISARMED_READY = FollowerState(Authority.DISARMED, Inputs.READY)
ARMED_READY = FollowerState(Authority.ARMED, Inputs.READY)
FAILING = FollowerState(Authority.ARMED, Inputs.FAILSAFE, failsafe='pose time-out',
                        since_ns=5)
FAULTED = FollowerState(Authority.FAULTED, Inputs.READY, reason='boom')


# -- the transitions as functions -------------------------------------------------------
@pytest.mark.parametrize('armed, authority', [(True, Authority.ARMED),
                                              (False, Authority.DISARMED)])
def test_a_follower_starts_waiting_armed_only_when_asked(armed, authority):
    state = fs.start(armed)
    assert state == FollowerState(authority, Inputs.WAITING)
    assert state.armed is armed and not state.ready and state.faulted is None


@pytest.mark.parametrize('before', [fs.start(False), FAILING, DISARMED_READY, FAULTED])
def test_good_inputs_make_any_inputs_ready_and_end_the_failsafe(before):
    after = fs.accept(before)
    assert after.inputs is Inputs.READY and after.ready
    assert after.failsafe is None and after.since_ns is None
    assert (after.authority, after.reason) == (before.authority, before.reason)


@pytest.mark.parametrize('before', [fs.start(True), ARMED_READY, FAULTED])
def test_a_rejected_input_fails_safe_from_now(before):
    after = fs.reject(before, 'stamp in the future', 42)
    assert after.inputs is Inputs.FAILSAFE and not after.ready
    assert (after.failsafe, after.since_ns) == ('stamp in the future', 42)
    assert after.authority is before.authority


def test_a_failsafe_that_goes_on_keeps_its_start_and_takes_the_newest_reason():
    after = fs.reject(FAILING, 'reference time-out', 99)
    assert (after.failsafe, after.since_ns) == ('reference time-out', 5)
    unknown = FollowerState(Authority.ARMED, Inputs.FAILSAFE, failsafe='two leaders')
    assert fs.reject(unknown, 'two leaders', 7).since_ns == 7   # the start was unknown


def test_waiting_for_a_neighbour_ends_ready_but_not_a_failsafe():
    assert fs.wait(ARMED_READY) == FollowerState(Authority.ARMED, Inputs.WAITING)
    assert fs.wait(FAILING) == FAILING
    assert fs.wait(fs.start(False)) == fs.start(False)


@pytest.mark.parametrize('before', [DISARMED_READY, FAULTED,
                                    FollowerState(Authority.DISARMED, Inputs.READY, 'x')])
def test_arming_arms_and_clears_a_fault_or_a_disarm_reason(before):
    after = fs.arm(before)
    assert after == FollowerState(Authority.ARMED, Inputs.READY)
    assert after.armed and after.faulted is None


def test_disarming_disarms_an_armed_follower_with_the_reason_and_nothing_else():
    assert fs.disarm(ARMED_READY, '~/disarm') == FollowerState(Authority.DISARMED,
                                                               Inputs.READY, '~/disarm')
    first = fs.disarm(ARMED_READY, 'team stop')
    assert fs.disarm(first, '~/disarm') == first          # the first reason stays
    assert fs.disarm(FAULTED, '~/disarm') == FAULTED      # the fault stays latched


@pytest.mark.parametrize('before', [fs.start(True), DISARMED_READY, FAILING, FAULTED])
def test_a_fault_latches_from_any_authority_and_a_newer_fault_replaces_it(before):
    after = fs.fault(before, 'non-finite command')
    assert after.authority is Authority.FAULTED and after.faulted == 'non-finite command'
    assert not after.armed and after.inputs is before.inputs


# -- the supervisor's events --------------------------------------------------------------
def reference(stamp, p=(0.2, 0.1, 0.05)):
    return Reference(to_s(stamp), np.array(p), np.zeros(3), np.zeros(3))


class Follower:
    """One supervisor and a test clock (node time = steady time = stamps)."""

    def __init__(self, armed=False, neighbours=None):
        self.now = T0
        self.sup = FollowerSupervisor(LIMITS, 1.0, 0.5, 'world', False, self.now, armed,
                                      neighbours=neighbours)

    def step(self, frame='world', dt_ns=PERIOD, p=(0.2, 0.1, 0.05)):
        self.now += dt_ns
        self.sup.on_reference(self.now - 2 * MS, 'world', reference(self.now - 2 * MS, p),
                              self.now, self.now)
        decision = self.sup.on_pose(self.now, frame, POSE, self.now, self.now)
        if decision.action is Action.CONTROL:
            self.sup.controlled(np.zeros(2), 24.0)
        return decision

    def state(self):
        return self.sup.state.authority, self.sup.state.inputs


@pytest.fixture
def running():
    f = Follower()
    f.step()
    assert f.sup.arm().success
    for _ in range(3):
        assert f.step().action is Action.CONTROL
    assert f.state() == (Authority.ARMED, Inputs.READY)
    f.sup.take_logs()
    return f


def test_a_good_pose_makes_a_waiting_follower_ready_and_the_views_follow():
    f = Follower()
    assert f.state() == (Authority.DISARMED, Inputs.WAITING) and not f.sup.ready
    assert f.step().reason == 'disarmed'
    assert f.state() == (Authority.DISARMED, Inputs.READY)
    assert f.sup.ready and not f.sup.armed and f.sup.failsafe is None


def test_a_rejected_pose_fails_safe_and_a_good_one_ends_it(running):
    assert running.step(frame='odom').action is Action.ZERO
    assert running.state() == (Authority.ARMED, Inputs.FAILSAFE)
    assert 'odom' in running.sup.failsafe and running.sup.state.since_ns == running.now
    assert running.step().action is Action.CONTROL
    assert running.state() == (Authority.ARMED, Inputs.READY)


def test_the_watchdog_time_out_fails_safe(running):
    running.now += 600 * MS
    tick = running.sup.watchdog(running.now, running.now)
    assert tick.reason is not None
    assert running.state() == (Authority.ARMED, Inputs.FAILSAFE)
    assert running.sup.failsafe == tick.reason


def test_two_leaders_fail_safe_even_when_faulted():
    f = Follower()
    f.step()
    f.sup.fault('boom')
    f.sup.reference_publishers(2, f.now, f.now)
    assert f.state() == (Authority.FAULTED, Inputs.FAILSAFE) and f.sup.mode is Mode.FAULT
    assert 'publishers' in f.sup.arm().message


def test_waiting_for_a_neighbour_is_not_ready():
    options = SafetyOptions.from_params({'safety.enabled': True, 'safety.range': 3.0})
    nb = Neighbours(['follower_2'], options, 'world', 500 * MS, 250 * MS)
    f = Follower(neighbours=nb)
    f.step()   # follower_2 not heard yet
    assert f.state() == (Authority.DISARMED, Inputs.WAITING) and f.sup.mode is Mode.WAITING
    f.step(frame='odom')
    f.step()   # good own inputs, follower_2 still unheard: the fail-safe goes on
    assert f.state() == (Authority.DISARMED, Inputs.FAILSAFE) and f.sup.mode is Mode.WAITING
    f.now += PERIOD
    nb.on_pose('follower_2', f.now, 'world', np.array([10.0, 0.0, math.pi]), f.now, f.now)
    f.now -= PERIOD
    f.step()
    assert f.state() == (Authority.DISARMED, Inputs.READY)


def test_arming_is_refused_unless_ready_and_not_team_stopped():
    f = Follower()
    assert not f.sup.arm().success
    assert f.state() == (Authority.DISARMED, Inputs.WAITING)
    f.step()
    f.sup.team_stop(True)
    assert not f.sup.arm().success and f.state() == (Authority.DISARMED, Inputs.READY)
    f.sup.team_stop(False)
    assert f.sup.arm().success and f.state() == (Authority.ARMED, Inputs.READY)


def test_arming_a_faulted_ready_follower_clears_the_fault():
    f = Follower()
    f.step()
    f.sup.fault('boom')
    assert f.state() == (Authority.FAULTED, Inputs.READY) and f.sup.faulted == 'boom'
    answer = f.sup.arm()
    assert answer.success and answer.reset_controller
    assert f.state() == (Authority.ARMED, Inputs.READY) and f.sup.faulted is None


@pytest.mark.parametrize('how', ['disarm', 'team stop', 'resume window', 'leader restart'])
def test_each_way_of_disarming_leaves_the_reason_in_the_state(running, how):
    if how == 'disarm':
        running.sup.disarm()
        expected = '~/disarm'
    elif how == 'team stop':
        assert running.sup.team_stop(True)
        expected = 'team stop'
    elif how == 'resume window':
        for silence in (600 * MS, 1100 * MS):   # the time-out, then past resume_window
            running.now += silence
            running.sup.watchdog(running.now, running.now)
        expected = 'resume_window'
    else:
        running.sup.reference_publishers(1, running.now, running.now)
        running.sup.reference_publishers(0, running.now, running.now)
        running.sup.reference_publishers(1, running.now, running.now)
        expected = 'leader restarted'
    assert running.sup.state.authority is Authority.DISARMED and not running.sup.armed
    assert expected in running.sup.state.reason
    assert running.step().action is Action.ZERO


def test_a_fault_latches_and_disarming_keeps_it(running):
    running.sup.fault('non-finite command')
    assert running.state() == (Authority.FAULTED, Inputs.READY)
    running.sup.disarm()
    assert running.sup.faulted == 'non-finite command' and running.sup.mode is Mode.FAULT
    assert running.step().reason == 'non-finite command'


def test_the_supervisor_hands_log_lines_with_a_level_type(running):
    running.step(frame='odom')
    levels = [line.level for line in running.sup.take_logs()]
    assert levels and all(isinstance(level, LogLevel) for level in levels)
    assert LogLevel.WARNING in levels and LogLevel.WARNING == 'warning'
