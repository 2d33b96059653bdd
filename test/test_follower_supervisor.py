"""
The follower's decisions without DDS: every fail-safe path of the supervisor.

Stamps and clocks are integer nanoseconds chosen by the test; the supervisor is
given what the node would hand it after converting a message.
"""

import numpy as np
import pytest

from wmr_formation_ros.core.leader import Reference
from wmr_formation_ros.core.timing import to_s
from wmr_formation_ros.interface.diagnostics import Mode
from wmr_formation_ros.supervision.supervisor import (Action, changes_formation,
                                                      FollowerSupervisor, needs_rebuild,
                                                      SafetyLimits, WATCHDOG_MAX_NS)

MS = 1_000_000
T0 = 1_000_000 * MS            # the node clock at start-up (1000 s)
PERIOD = 20 * MS
LIMITS = SafetyLimits(pose_timeout_ns=500 * MS, reference_timeout_ns=500 * MS,
                      max_future_ns=250 * MS, period_ns=PERIOD)
POSE = np.array([-1.0, 1.0, 0.1])


def reference(stamp, velocity=(0.0, 0.0, 0.0)):
    return Reference(to_s(stamp), np.array([0.2, 0.1, 0.05]), np.array(velocity),
                     np.zeros(3))


class Clock:
    """One follower and a test clock (node time = steady time = ``now``)."""

    def __init__(self, lockstep=False, limits=LIMITS):
        self.now = T0
        self.sup = FollowerSupervisor(limits, 1.0, 0.5, 'world', lockstep, self.now)

    def ref(self, stamp=None, frame='world', error=None, **kwargs):
        stamp = self.now if stamp is None else stamp
        return self.sup.on_reference(stamp, frame, reference(stamp, **kwargs), self.now,
                                     self.now, error)

    def pose(self, stamp=None, frame='world', error=None):
        stamp = self.now if stamp is None else stamp
        return self.sup.on_pose(stamp, frame, POSE, self.now, self.now, error)

    def step(self, dt_ns=PERIOD):
        """Run a normal real-time step: reference, then the pose at the same stamp."""
        self.now += dt_ns
        self.ref(self.now - 2 * MS)
        decision = self.pose()
        if decision.action is Action.CONTROL:
            self.sup.controlled(np.zeros(2), 24.0)
        return decision

    def warnings(self):
        return [text for level, text in self.sup.take_logs() if level == 'warning']


@pytest.fixture
def f():
    follower = Clock()
    for _ in range(3):
        assert follower.step().action is Action.CONTROL
    follower.sup.take_logs()
    return follower


def test_first_pose_controls_with_zero_step_then_the_stamp_difference():
    c = Clock()
    assert c.sup.mode is Mode.WAITING
    c.ref()
    first = c.pose()
    assert first.action is Action.CONTROL and first.dt == 0.0
    assert not first.restart_observer   # the observer starts as configured
    c.sup.controlled(np.zeros(2), 24.0)
    assert c.sup.mode is Mode.RUNNING and c.sup.take_mode_change()
    second = c.step(PERIOD)
    assert second.dt == pytest.approx(0.02) and not second.restart_observer
    assert (second.rho, second.theta) == (1.0, 0.5)
    np.testing.assert_array_equal(second.rates, np.zeros(4))


def test_reference_is_extrapolated_to_the_pose_stamp(f):
    f.now += PERIOD
    f.ref(f.now - 10 * MS, velocity=(1.0, -2.0, 0.0))
    d = f.pose()
    ref = d.reference
    assert ref.t == to_s(f.now)
    np.testing.assert_allclose(ref.p[:2], [0.2 + 0.01, 0.1 - 0.02])


@pytest.mark.parametrize('case, expected', [
    ({'frame': 'odom'}, "pose frame 'odom' is not 'world'"),
    ({'error': 'pose: non-finite value [nan, 0.0, 0.0]'}, 'non-finite'),
    ('future', 'in the future'),
])
def test_untrusted_poses_are_answered_with_zero_and_recovered_from(f, case, expected):
    f.now += PERIOD
    f.ref(f.now - 2 * MS)
    if case == 'future':
        d = f.pose(stamp=f.now + 300 * MS)
    else:
        d = f.pose(**case)
    assert d.action is Action.ZERO and expected in d.reason
    assert f.sup.mode is Mode.FAILSAFE and f.sup.message.startswith('failsafe:')
    assert f.warnings() == [f'fail-safe: {d.reason}; publishing zero voltages']
    good = f.step()
    assert good.action is Action.CONTROL and not good.restart_observer
    assert f.sup.mode is Mode.RUNNING
    assert any('resumed control after fail-safe' in text for _l, text in f.sup.take_logs())


@pytest.mark.parametrize('offset, kind', [(0, 'repeated'), (-10 * MS, 'out_of_order')])
def test_repeated_and_reordered_poses_are_dropped_silently_and_counted(f, offset, kind):
    last = f.sup.prev_stamp
    f.now += PERIOD
    f.ref(f.now - 2 * MS)
    f.sup.take_logs()
    d = f.pose(stamp=last + offset)
    assert d.action is Action.IGNORE   # no output: the wheels keep the last command
    assert f.sup.dropped == {'repeated': 0, 'out_of_order': 0, kind: 1}
    assert f.sup.mode is Mode.RUNNING and f.sup.take_logs() == []
    good = f.step()   # the stream goes on as if the dropped pose had not come
    assert good.action is Action.CONTROL and not good.restart_observer


def test_a_source_that_only_repeats_itself_times_out():
    c = Clock(limits=SafetyLimits(500 * MS, 2000 * MS, 250 * MS, PERIOD))
    for _ in range(3):
        c.step()
    frozen = c.sup.prev_stamp
    zeros = 0
    for _ in range(60):   # 1.2 s of the same pose again and again
        c.now += PERIOD
        c.ref(c.now)
        assert c.pose(stamp=frozen).action is Action.IGNORE
        zeros += c.sup.watchdog(c.now, c.now).publish_zero
    assert c.sup.mode is Mode.FAILSAFE and 'pose timeout' in c.sup.message
    assert zeros > 20   # the watchdog keeps the wheels at zero at the control rate
    assert c.sup.dropped['repeated'] == 60


def test_a_burst_of_rejections_is_logged_once(f):
    for _ in range(4):
        f.now += PERIOD
        assert f.pose(frame='map').action is Action.ZERO
    assert len(f.warnings()) == 1
    f.step()
    f.now += PERIOD
    f.pose(frame='map')
    assert len(f.warnings()) == 1   # a new burst


def test_no_reference_zeroes():
    c = Clock()
    d = c.pose()
    assert d.action is Action.ZERO and d.reason == 'no leader reference received'


def test_stale_reference_zeroes(f):
    f.now += PERIOD
    f.ref(f.now - 800 * MS)   # older than the newest: ignored
    assert 'reference ignored' in f.warnings()[0]
    f.sup.take_logs()
    f.now += 600 * MS
    f.ref(f.now - 550 * MS)   # newer, yet 0.55 s from the pose
    d = f.pose()
    assert d.action is Action.ZERO and 'leader reference stale' in d.reason


def test_reference_arrival_timeout_zeroes(f):
    f.now += PERIOD
    f.ref(f.now + 200 * MS)   # stamped ahead (allowed), then the leader falls silent
    f.now += 600 * MS
    d = f.sup.on_pose(f.now, 'world', POSE, f.now, f.now)   # 0.4 s from the reference
    assert d.action is Action.ZERO and d.reason.startswith('reference timeout')


@pytest.mark.parametrize('kwargs, expected', [
    ({'frame': 'odom'}, "reference frame 'odom'"),
    ({'error': 'reference: non-finite velocity'}, 'non-finite velocity'),
])
def test_rejected_reference_zeroes_until_a_good_one(f, kwargs, expected):
    f.now += PERIOD
    assert f.ref(**kwargs).action is Action.IGNORE
    assert f.warnings() == [f'reference rejected: {f.sup.reference_error}']
    d = f.pose()
    assert d.action is Action.ZERO and expected in d.reason
    assert f.step().action is Action.CONTROL
    assert ('info', 'valid leader reference again') in f.sup.take_logs()


def test_reference_from_the_future_is_rejected(f):
    f.now += PERIOD
    f.ref(stamp=f.now + 300 * MS)
    assert 'in the future' in f.sup.reference_error


def test_watchdog_pose_timeout_zeroes_at_the_control_rate_then_restarts_the_observer(f):
    last = f.now
    ticks = []
    while f.now < last + 800 * MS:
        f.now += PERIOD // 2
        f.ref(f.now)   # references keep coming, poses stop
        ticks.append((f.now - last, f.sup.watchdog(f.now, f.now)))
    zeros = [t for t, tick in ticks if tick.publish_zero]
    assert zeros[0] == 510 * MS   # first tick after pose_timeout
    assert all(tick.reason.startswith('pose timeout') for t, tick in ticks if t > 500 * MS)
    gaps = np.diff(zeros)
    assert gaps.min() >= 0.75 * PERIOD and gaps.max() <= PERIOD   # ~ the control rate
    assert f.sup.mode is Mode.FAILSAFE and len(f.warnings()) == 1
    d = f.step()
    assert d.action is Action.CONTROL and d.restart_observer and d.dt == 0.0
    assert any('observer re-initialised' in text for _l, text in f.sup.take_logs())
    after = f.step()
    assert not after.restart_observer and after.dt == pytest.approx(0.02)


def test_watchdog_sleeps_until_the_next_deadline_while_data_flows(f):
    tick = f.sup.watchdog(f.now, f.now)
    assert not tick.publish_zero and tick.reason is None
    assert tick.period_ns == WATCHDOG_MAX_NS           # deadline 0.5 s away: capped
    assert f.sup.watchdog(f.now, f.now).period_ns is None   # unchanged: no re-arm
    f.now += 450 * MS
    tick = f.sup.watchdog(f.now, f.now)
    assert tick.period_ns == 51 * MS   # 1 ms after the pose deadline
    f.now += 100 * MS
    tick = f.sup.watchdog(f.now, f.now)
    assert tick.reason is not None and tick.period_ns == PERIOD // 2   # failing: fast


def test_stamp_gap_restarts_the_observer(f):
    d = f.step(600 * MS)
    assert d.action is Action.CONTROL and d.restart_observer and d.dt == 0.0


def test_restarted_source_is_accepted_after_a_silence():
    c = Clock(limits=SafetyLimits(500 * MS, 2000 * MS, 250 * MS, PERIOD))
    for _ in range(3):
        c.step()
    last = c.sup.prev_stamp
    c.now += PERIOD
    c.ref(c.now)
    assert c.pose(stamp=last - 10 * MS).action is Action.IGNORE   # dropped while it runs
    c.now += 600 * MS
    c.sup.watchdog(c.now, c.now)   # no accepted pose for 0.6 s: forget the time line
    c.ref(c.now)
    d = c.pose(stamp=last - 10 * MS)   # the source restarted with older stamps
    assert d.action is Action.CONTROL and d.restart_observer


def test_lockstep_waits_for_its_reference_and_ignores_resent_poses():
    c = Clock(lockstep=True)
    c.ref(T0)
    assert c.pose(T0).action is Action.CONTROL
    assert c.pose(T0).action is Action.IGNORE            # re-sent step
    assert c.pose(T0 + PERIOD).action is Action.IGNORE   # waits for reference(t1)
    d = c.ref(T0 + PERIOD)
    assert d.action is Action.CONTROL and d.stamp_ns == T0 + PERIOD
    assert d.dt == pytest.approx(0.02) and d.reference.t == to_s(T0 + PERIOD)
    assert c.pose(T0 + 2 * PERIOD).action is Action.IGNORE
    bad = c.ref(T0 + 2 * PERIOD, frame='odom')           # the awaited reference is bad
    assert bad.action is Action.ZERO and bad.stamp_ns == T0 + 2 * PERIOD
    assert c.sup.watchdog_ns == PERIOD // 2               # (no watchdog runs in lockstep)


def test_lockstep_pose_with_the_reference_already_there_is_controlled_at_once():
    c = Clock(lockstep=True)
    c.ref(T0 + PERIOD)   # the leader publishes one period ahead
    assert c.pose(T0).action is Action.CONTROL
    assert c.pose(T0 + PERIOD).action is Action.CONTROL


def test_formation_change_is_a_jump_before_the_first_pose_then_smooth():
    c = Clock()
    plan = c.sup.plan_formation(1.2, 0.4, 3.0)
    assert plan.jump
    c.sup.apply_formation(plan)
    c.ref()
    d = c.pose()
    assert (d.rho, d.theta) == (1.2, 0.4)
    plan = c.sup.plan_formation(1.5, 0.2, 1.0)
    assert not plan.jump and plan.t0 == to_s(c.now) and plan.duration == 1.0
    assert c.step().rho == 1.2   # planning alone changes nothing
    c.sup.apply_formation(plan)
    mid = c.step(480 * MS)
    assert 1.2 < mid.rho < 1.5 and 0.2 < mid.theta < 0.4 and np.all(mid.rates[:2] != 0.0)
    end = c.step(600 * MS)
    assert (end.rho, end.theta) == (1.5, 0.2)
    np.testing.assert_array_equal(end.rates, np.zeros(4))


def test_formation_path_through_an_unusable_formation_is_refused(f):
    with pytest.raises(ValueError, match='formation transition'):
        f.sup.plan_formation(1.0, -1.56, 3.0)


def test_saturation_and_mode_changes_are_reported_once(f):
    f.sup.take_mode_change()
    f.sup.controlled(np.array([1.0, -24.0]), 24.0)
    assert f.sup.mode is Mode.SATURATING and f.sup.take_mode_change()
    f.sup.controlled(np.array([30.0, 0.0]), 24.0)
    assert not f.sup.take_mode_change()
    assert Mode.SATURATING.level == 1 and Mode.FAILSAFE.level == 2
    assert Mode.RUNNING.reports_values and not Mode.FAILSAFE.reports_values


def test_which_parameter_changes_rebuild_the_controller(f):
    plan = f.sup.plan_formation(1.2, 0.4, 3.0)
    assert changes_formation(['formation.rho']) and not changes_formation(['proposed.k_p'])
    assert not needs_rebuild(['formation.rho', 'formation.transition_time'], plan)
    assert needs_rebuild(['formation.rho', 'proposed.k_p'], plan)
    assert needs_rebuild(['formation.transition_time'], None)
