"""
Issue #19 without DDS: the resume policy and the team stop of one follower's supervisor.

A fail-safe of at most ``resume_window`` resumes with the voltage ramp and the
re-approach; a longer one, a restarted leader and the team stop disarm, and nothing
moves until ``arm``.  Stamps and clocks are integer nanoseconds chosen by the test.
"""

import numpy as np
import pytest

from wmr_formation_ros.core.leader import Reference
from wmr_formation_ros.core.timing import to_s
from wmr_formation_ros.interface.diagnostics import Mode
from wmr_formation_ros.supervision.supervisor import Action, FollowerSupervisor, SafetyLimits

MS = 1_000_000
T0 = 1_000_000 * MS
PERIOD = 20 * MS
RAMP = 1000 * MS
WINDOW = 1000 * MS
LIMITS = SafetyLimits(pose_timeout_ns=500 * MS, reference_timeout_ns=500 * MS,
                      max_future_ns=250 * MS, period_ns=PERIOD, ramp_ns=RAMP,
                      reference_jump_m=0.05, reapproach_speed=0.5, resume_window_ns=WINDOW)
POSE = np.array([-1.0, 1.0, 0.1])
LEADER = np.array([0.2, 0.1, 0.05])


class Follower:
    """One supervisor with a test clock; ``step`` sends a reference and a pose."""

    def __init__(self, armed=True):
        self.now = T0
        self.sup = FollowerSupervisor(LIMITS, 1.0, 0.5, 'world', False, self.now, armed)

    def ref(self, stamp=None, p=LEADER):
        stamp = self.now if stamp is None else stamp
        ref = Reference(to_s(stamp), np.array(p, dtype=float), np.zeros(3), np.zeros(3))
        return self.sup.on_reference(stamp, 'world', ref, self.now, self.now)

    def step(self, dt_ns=PERIOD, pose=POSE, error=None):
        self.now += dt_ns
        self.ref(self.now - 2 * MS)
        d = self.sup.on_pose(self.now, 'world', pose, self.now, self.now, error)
        if d.action is Action.CONTROL:
            self.sup.controlled(np.zeros(2), 24.0)
        return d

    def silence(self, duration_ns):
        """No input for ``duration_ns``: the watchdog runs each half period."""
        end = self.now + duration_ns
        while self.now < end:
            self.now += PERIOD // 2
            self.sup.watchdog(self.now, self.now)

    def logs(self, level):
        return [text for lvl, text in self.sup.take_logs() if lvl == level]


@pytest.fixture
def running():
    f = Follower()
    for _ in range(int(RAMP / PERIOD) + 5):   # past the ramp of the start
        assert f.step().action is Action.CONTROL
    assert f.step().authority == 1.0
    f.sup.take_logs()
    return f


def test_a_short_failsafe_resumes_with_the_voltage_ramp_and_a_reapproach(running):
    f = running
    f.silence(800 * MS)   # pose time-out after 0.5 s: 0.3 s of fail-safe < resume_window
    assert f.sup.mode is Mode.FAILSAFE and f.sup.armed
    d = f.step()
    assert d.action is Action.CONTROL and f.sup.armed
    assert d.authority < 0.05   # the ramp starts again from (nearly) zero authority
    assert f.sup.arming.reapproach is not None   # from where the robot stands
    authorities = [f.step().authority for _ in range(int(RAMP / PERIOD) + 2)]
    assert np.all(np.diff(authorities) >= 0) and authorities[-1] == 1.0
    assert f.sup.mode is Mode.RUNNING


def test_a_failsafe_longer_than_the_resume_window_disarms_at_once(running):
    f = running
    f.silence(500 * MS + WINDOW - 40 * MS)   # still inside the window
    assert f.sup.armed
    f.silence(80 * MS)                       # beyond it: disarmed while still failing safe
    assert not f.sup.armed
    assert any('resume_window' in t for t in f.logs('warning'))
    for _ in range(10):   # the poses are back: ready, but nothing moves
        d = f.step()
        assert d.action is Action.ZERO and d.reason == 'disarmed'
    assert f.sup.mode is Mode.DISARMED and 'resume_window' in f.sup.message
    assert f.sup.ready and f.sup.arm().success
    d = f.step()
    assert d.action is Action.CONTROL and d.restart_observer and d.authority < 0.05


def test_rejected_poses_for_longer_than_the_window_disarm(running):
    f = running
    for _ in range(int(WINDOW / PERIOD) + 3):
        assert f.step(error='position is not finite').action is Action.ZERO
    assert not f.sup.armed
    assert f.step().action is Action.ZERO and f.sup.mode is Mode.DISARMED


def test_a_single_rejected_pose_resumes_with_the_ramp(running):
    f = running
    assert f.step(error='position is not finite').action is Action.ZERO
    d = f.step()
    assert d.action is Action.CONTROL and d.authority < 0.05 and f.sup.armed


def test_a_failsafe_before_control_began_does_not_disarm_an_armed_at_start_follower():
    f = Follower(armed=True)   # arm_on_start (simulation): poses come 3 s late
    f.silence(3000 * MS)
    assert f.step().action is Action.CONTROL and f.sup.armed


def test_a_leader_whose_publisher_left_and_came_back_disarms(running):
    f = running
    f.sup.reference_publishers(1, f.now, f.now)
    f.sup.reference_publishers(0, f.now, f.now)   # the leader process ended
    assert f.sup.armed
    f.sup.reference_publishers(1, f.now, f.now)   # a new one
    assert not f.sup.armed
    assert any('leader restarted' in t for t in f.logs('warning'))
    assert f.step().action is Action.ZERO


def test_a_reference_gap_within_the_window_is_no_restart(running):
    f = running
    f.now += 600 * MS   # the leader froze 0.6 s (reference time-out 0.5 s)
    f.sup.watchdog(f.now, f.now)
    assert f.sup.mode is Mode.FAILSAFE
    d = f.step()
    assert d.action is Action.CONTROL and f.sup.armed


def test_the_team_stop_disarms_and_refuses_arming_until_released(running):
    f = running
    assert f.sup.team_stop(True)   # was armed: the node publishes zero at once
    assert not f.sup.armed
    d = f.step()
    assert d.action is Action.ZERO
    answer = f.sup.arm()
    assert not answer.success and '/team/estop' in answer.message
    assert f.sup.mode is Mode.DISARMED and 'team stop' in f.sup.message
    assert not f.sup.team_stop(False)
    assert f.step().action is Action.ZERO   # a release arms nobody
    assert f.sup.arm().success and f.step().action is Action.CONTROL


def test_a_failsafe_before_the_first_control_is_no_resume():
    f = Follower(armed=True)   # arm_on_start: the first reference comes 3 s late
    f.silence(3000 * MS)
    d = f.step()
    # full authority and no re-approach at the first pose: the paper's transient
    assert d.action is Action.CONTROL and d.authority == 1.0
    assert f.sup.arming.reapproach is None and f.sup.arming.pending is None
