"""
Issue #14 without DDS: arming, ramp, re-approach, time line, two leaders, faults, bounds.

The voltage ramp, the re-approach after jumps, the reference time line, two
leaders, latched faults and the bounded safety parameters.

Stamps and clocks are integer nanoseconds chosen by the test (as in
test_follower_supervisor.py).
"""

import numpy as np
import pytest

from wmr_formation_ros.core.formation import output
from wmr_formation_ros.core.leader import Reference
from wmr_formation_ros.core.timing import to_s
from wmr_formation_ros.interface.diagnostics import ERROR, Mode, OK
from wmr_formation_ros.supervision import validation as check
from wmr_formation_ros.supervision.arming import PEAK_RATE, Reapproach, smoothstep
from wmr_formation_ros.supervision.supervisor import Action, FollowerSupervisor, SafetyLimits

MS = 1_000_000
T0 = 1_000_000 * MS
PERIOD = 20 * MS
RAMP = 1000 * MS
SPEED = 0.5   # m/s
LIMITS = SafetyLimits(pose_timeout_ns=500 * MS, reference_timeout_ns=500 * MS,
                      max_future_ns=250 * MS, period_ns=PERIOD, ramp_ns=RAMP,
                      reference_jump_m=0.05, reapproach_speed=SPEED)
RHO, THETA = 1.0, 0.5
POSE = np.array([-1.0, 1.0, 0.1])
LEADER = np.array([0.2, 0.1, 0.05])


def reference(stamp, p=LEADER, velocity=(0.0, 0.0, 0.0)):
    return Reference(to_s(stamp), np.array(p, dtype=float), np.array(velocity, dtype=float),
                     np.zeros(3))


class Follower:
    """One supervisor and a test clock, disarmed at start unless ``armed``."""

    def __init__(self, armed=False, limits=LIMITS):
        self.now = T0
        self.sup = FollowerSupervisor(limits, RHO, THETA, 'world', False, self.now, armed)

    def ref(self, stamp=None, **kwargs):
        stamp = self.now if stamp is None else stamp
        return self.sup.on_reference(stamp, 'world', reference(stamp, **kwargs), self.now,
                                     self.now)

    def step(self, dt_ns=PERIOD, pose=POSE, **ref):
        self.now += dt_ns
        self.ref(self.now - 2 * MS, **ref)
        decision = self.sup.on_pose(self.now, 'world', pose, self.now, self.now)
        if decision.action is Action.CONTROL:
            self.sup.controlled(np.zeros(2), 24.0)
        return decision

    def logs(self, level=None):
        return [t for lv, t in self.sup.take_logs() if level is None or lv == level]


def test_a_disarmed_follower_answers_good_input_with_zero_and_reports_ready():
    f = Follower()
    assert not f.sup.armed and f.sup.mode is Mode.WAITING
    refused = f.sup.arm()
    assert not refused.success and 'not ready' in refused.message
    d = f.step()
    assert d.action is Action.ZERO and d.reason == 'disarmed'
    assert f.sup.ready and f.sup.mode is Mode.DISARMED and f.sup.mode.level == OK
    assert f.sup.failsafe is None


def test_arming_is_refused_while_the_inputs_fail():
    f = Follower()
    f.step()
    f.now += PERIOD
    f.sup.on_pose(f.now, 'odom', POSE, f.now, f.now)   # wrong frame: not ready
    answer = f.sup.arm()
    assert not answer.success and "frame 'odom'" in answer.message
    assert f.step().action is Action.ZERO
    assert f.sup.arm().success


def test_after_arming_the_voltage_limit_ramps_up_over_arm_ramp_time():
    f = Follower()
    f.step()
    assert f.sup.arm().success and f.sup.armed
    authority = []
    for _ in range(60):
        d = f.step()
        assert d.action is Action.CONTROL
        authority.append(d.authority)
    assert authority[0] == 0.0
    # linear in the pose stamps: k periods after the first controlled pose
    np.testing.assert_allclose(authority[:50], np.arange(50) * PERIOD / RAMP)
    assert authority[50:] == [1.0] * 10
    assert 'voltage ramp' in f.sup.message or f.sup.mode is Mode.RUNNING


def test_armed_at_start_has_full_authority_and_no_reapproach():
    f = Follower(armed=True)
    d = f.step()
    assert d.action is Action.CONTROL and d.authority == 1.0
    np.testing.assert_array_equal(d.reference.z, LEADER[:2])


def test_arming_reapproaches_from_the_robot_s_own_output():
    f = Follower()
    f.step()
    f.sup.arm()
    first = f.step()
    z_robot = output(POSE, RHO, THETA)
    np.testing.assert_allclose(first.reference.z, z_robot)   # starts where the robot is
    np.testing.assert_allclose(first.reference.z_dot, 0.0, atol=1e-12)
    distance = np.hypot(*(z_robot - LEADER[:2]))
    duration = PEAK_RATE * distance / SPEED
    refs, speeds = [], []
    for _ in range(int(duration / 0.02) + 5):
        d = f.step()
        refs.append(d.reference.z)
        speeds.append(np.hypot(*d.reference.z_dot))
    assert max(speeds) <= SPEED * (1 + 1e-9)                  # never a dash
    assert max(speeds) > 0.9 * SPEED
    np.testing.assert_array_equal(refs[-1], LEADER[:2])      # then the leader itself
    assert any('re-approach (arming)' in t for t in f.logs('info'))


def test_smoothstep_and_reapproach_are_continuous_at_both_ends():
    assert smoothstep(0.0) == (0.0, 0.0, 0.0) and smoothstep(1.0) == (1.0, 0.0, 0.0)
    assert smoothstep(0.5)[1] == pytest.approx(PEAK_RATE)
    ref = reference(0)
    plan = Reapproach.plan(POSE, RHO, THETA, ref, 0, SPEED, PERIOD)
    np.testing.assert_allclose(plan.apply(ref, 0).z, output(POSE, RHO, THETA))
    np.testing.assert_allclose(plan.apply(ref, plan.duration_ns).z, ref.z)
    there = Reference(0.0, np.r_[output(POSE, RHO, THETA), 0.0], np.zeros(3), np.zeros(3))
    near = Reapproach.plan(POSE, RHO, THETA, there, 0, SPEED, PERIOD)
    assert near is None   # already there: nothing to plan


@pytest.fixture
def armed():
    f = Follower(armed=True)
    for _ in range(5):
        assert f.step().action is Action.CONTROL
    f.logs()
    return f


def test_a_leader_reset_disarms_then_arming_reapproaches_smoothly_not_a_dash(armed):
    f = armed
    far = LEADER + np.array([3.0, -2.0, 0.0])     # ~/reset: the reference jumps 3.6 m
    f.ref(f.now + 10 * MS, p=far)
    assert any('leader restarted' in t and 'jumped 3.6' in t for t in f.logs('warning'))
    assert not f.sup.armed   # issue #19: a leader restart never drives the robot by itself
    for _ in range(3):
        assert f.step(p=far).action is Action.ZERO
    assert f.sup.mode is Mode.DISARMED and 'leader restarted' in f.sup.message
    assert f.sup.arm().success
    distance = np.hypot(*(output(POSE, RHO, THETA) - far[:2]))
    speeds = []
    for _ in range(int(PEAK_RATE * distance / SPEED / 0.02) + 2):
        d = f.step(p=far)
        assert d.action is Action.CONTROL
        speeds.append(np.hypot(*d.reference.z_dot))
    np.testing.assert_allclose(f.step(p=far).reference.z, far[:2])
    assert speeds[0] < 0.05 and max(speeds) <= SPEED * (1 + 1e-9)


def test_a_reference_stamp_gap_starts_a_reapproach(armed):
    f = armed
    f.now += 800 * MS
    f.ref()   # 0.8 s after the previous one (reference_timeout 0.5 s)
    assert any('stamp gap' in t for t in f.logs('warning'))
    assert f.sup.arming.pending is not None


def test_the_first_references_are_no_jump():
    f = Follower(armed=True)
    f.ref(f.now - 1500 * MS)   # latched samples, then the live stream after a gap
    f.logs()
    d = f.step()
    assert d.action is Action.CONTROL and f.sup.arming.reapproach is None
    np.testing.assert_array_equal(d.reference.z, LEADER[:2])   # the paper's transient


def test_small_reference_motion_is_not_a_jump(armed):
    f = armed
    f.step(p=LEADER + np.array([0.01, 0.0, 0.0]))
    assert f.sup.arming.pending is None and f.sup.arming.reapproach is None


def test_a_restarted_leader_is_accepted_as_a_new_time_line_after_reference_timeout(armed):
    f = armed
    early = f.now - 60_000 * MS     # a leader restarted with an earlier clock
    f.ref(early)
    assert f.sup.references.newest_stamp != early   # within reference_timeout: ignored
    f.now += 600 * MS               # no accepted reference for 0.6 s
    f.ref(early + 10 * MS)
    assert f.sup.references.newest_stamp == early + 10 * MS
    assert any('new leader reference time line' in t for t in f.logs('warning'))


def test_two_reference_publishers_fail_safe_until_one_remains(armed):
    f = armed
    f.sup.reference_publishers(2, f.now)
    assert f.sup.mode is Mode.FAILSAFE and f.sup.mode.level == ERROR
    assert any('2 publishers on /leader/reference' in t for t in f.logs('error'))
    d = f.step()
    assert d.action is Action.ZERO and '2 publishers' in d.reason
    assert not f.sup.arm().success or f.sup.armed   # armed stays armed, zero anyway
    f.sup.reference_publishers(1, f.now)
    f.step()   # the buffer was cleared: the next reference is the only one
    assert f.step().action is Action.CONTROL


def test_a_fault_is_latched_until_armed_again(armed):
    f = armed
    f.sup.fault('RuntimeError in the pose callback: injected')
    assert f.sup.mode is Mode.FAULT and f.sup.mode.level == ERROR and not f.sup.armed
    assert any('fault: RuntimeError' in t for t in f.logs('error'))
    for _ in range(3):
        d = f.step()
        assert d.action is Action.ZERO and 'injected' in d.reason
    f.sup.watchdog(f.now + 600 * MS, f.now + 600 * MS)   # a time-out keeps the fault
    assert f.sup.mode is Mode.FAULT
    f.step(dt_ns=700 * MS)
    answer = f.sup.arm()
    assert answer.success and answer.reset_controller
    d = f.step()
    assert d.action is Action.CONTROL and d.restart_observer


def test_disarm_zeroes_and_rearming_restarts_the_observer(armed):
    f = armed
    assert f.sup.disarm().success and not f.sup.armed
    assert f.step().action is Action.ZERO and f.sup.mode is Mode.DISARMED
    f.sup.arm()
    d = f.step()
    assert d.action is Action.CONTROL and d.restart_observer and d.dt == 0.0


VIEW = {'pose_timeout': 0.5, 'reference_timeout': 0.5, 'formation.transition_time': 3.0,
        'control_period': 0.02, 'hardware_voltage_limit': 24.0, 'max_future_stamp': 0.25,
        'quaternion_tolerance': 0.01, 'voltage_limit': 24.0, 'arm_ramp_time': 2.0,
        'reference_jump': 0.05, 'reapproach_speed': 0.5, 'resume_window': 1.0,
        'controller': 'proposed', 'proposed.k_p': [2.0, 2.0]}


@pytest.mark.parametrize('name', sorted(check.UPPER))
def test_every_safety_parameter_has_an_upper_bound(name):
    view = dict(VIEW, **{name: check.UPPER[name] * 1.001})
    if name == 'voltage_limit':
        view['hardware_voltage_limit'] = check.UPPER['hardware_voltage_limit']
    with pytest.raises(ValueError, match=f"'{name}' must be at most"):
        check.check_safety_parameters(view)
    view = dict(VIEW, **{name: 1e300})
    with pytest.raises(ValueError, match=name):   # the overflow of issue #14
        check.check_safety_parameters(view)
    check.check_safety_parameters(VIEW)


@pytest.mark.parametrize('name', check.LOCKED_WHILE_ARMED)
def test_safety_parameters_are_locked_while_armed(name):
    reason = check.armed_change_error(VIEW, {name: VIEW[name] * 0.5})
    assert f"'{name}' cannot change while armed" in reason and '~/disarm' in reason


def test_voltage_limit_may_only_be_lowered_while_armed():
    assert check.armed_change_error(VIEW, {'voltage_limit': 12.0}) is None
    assert 'only be lowered' in check.armed_change_error(VIEW, {'voltage_limit': 24.5})
    assert check.armed_change_error(VIEW, {'formation.transition_time': 1.0}) is None


@pytest.mark.parametrize('change', [{'proposed.k_p': [1.0, 1.0]}, {'controller': 'comparison'},
                                    {'robot.mass': 9.0}, {'observer.epsilon': 0.01}])
def test_gains_and_the_controller_are_refused_while_armed_unless_allowed(change):
    reason = check.armed_change_error(VIEW, change)
    assert 'cannot change while armed' in reason and 'allow_live_gain_changes' in reason
    assert check.armed_change_error(VIEW, change, allow_gains=True) is None
    same = {'proposed.k_p': [2.0, 2.0]}   # re-setting a value is no change
    assert check.armed_change_error(VIEW, same) is None
