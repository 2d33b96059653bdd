"""
A follower's neighbours without DDS (issue #22): bad input, stale, unknown near, waiting.

The rules of :mod:`wmr_formation_ros.supervision.neighbours` and how the supervisor
acts on them (fail safe naming the neighbour, no control and no arming before every
neighbour was heard, lockstep waits for the neighbours' poses), plus the scheduled
formation changes (``formation.changes.*``) on the leader's time line.
"""

import math

import numpy as np
import pytest

from wmr_formation_ros.core.formation_schedule import ScheduledChanges
from wmr_formation_ros.core.leader import Reference
from wmr_formation_ros.core.safety import SafetyOptions
from wmr_formation_ros.core.timing import to_s
from wmr_formation_ros.interface.diagnostics import Mode
from wmr_formation_ros.supervision.neighbours import Neighbours
from wmr_formation_ros.supervision.supervisor import Action, FollowerSupervisor, SafetyLimits

MS = 1_000_000
T0 = 1_000_000 * MS
PERIOD = 20 * MS
TIMEOUT = 500 * MS
LIMITS = SafetyLimits(pose_timeout_ns=TIMEOUT, reference_timeout_ns=TIMEOUT,
                      max_future_ns=250 * MS, period_ns=PERIOD)
OPTIONS = SafetyOptions.from_params({'safety.enabled': True, 'safety.range': 3.0})
OWN = np.array([0.0, 0.0, 0.0])
NEAR = np.array([1.0, 0.0, math.pi])    # 1 m away: within safety.range
FAR = np.array([10.0, 0.0, 0.0])


def neighbours(names=('follower_2', 'follower_3')):
    return Neighbours(names, OPTIONS, 'world', TIMEOUT, 250 * MS)


def reference(stamp):
    return Reference(to_s(stamp), np.array([0.2, 0.1, 0.05]), np.zeros(3), np.zeros(3))


class Team:
    """One follower with two neighbours and a test clock (node time = stamps)."""

    def __init__(self, lockstep=False, changes=None, armed=True):
        self.now = T0
        self.nb = neighbours()
        self.sup = FollowerSupervisor(LIMITS, 1.0, 0.5, 'world', lockstep, self.now,
                                      armed=armed, neighbours=self.nb, changes=changes)

    def ref(self, stamp=None, leader_ns=None):
        stamp = self.now if stamp is None else stamp
        return self.sup.on_reference(stamp, 'world', reference(stamp), self.now, self.now,
                                     leader_ns=leader_ns)

    def neighbour(self, name, pose, stamp=None, frame='world', error=None):
        stamp = self.now if stamp is None else stamp
        accepted = self.nb.on_pose(name, stamp, frame, pose, self.now, self.now, error)
        return accepted, self.sup.neighbour_arrived(self.now, self.now)

    def pose(self, stamp=None):
        stamp = self.now if stamp is None else stamp
        return self.sup.on_pose(stamp, 'world', OWN, self.now, self.now)

    def step(self, near=NEAR, far=FAR, skip=()):
        self.now += PERIOD
        self.ref(self.now - 2 * MS)
        for name, pose in (('follower_2', near), ('follower_3', far)):
            if name not in skip:
                self.neighbour(name, pose)
        return self.pose()


def test_no_control_and_no_arming_before_every_neighbour_was_heard():
    t = Team(armed=False)
    t.now += PERIOD
    t.ref(t.now - 2 * MS)
    t.neighbour('follower_2', NEAR)
    d = t.pose()
    assert d.action is Action.ZERO and 'follower_3' in d.reason
    assert t.sup.mode is Mode.WAITING and 'neighbour follower_3' in t.sup.message
    answer = t.sup.arm()
    assert not answer.success and 'follower_3' in answer.message
    d = t.step()   # both heard now: ready (disarmed: zeros), and it can be armed
    assert d.action is Action.ZERO and t.sup.ready
    assert t.sup.arm().success
    d = t.step()
    assert d.action is Action.CONTROL
    assert d.neighbours.shape == (2, 4) and np.all(np.isfinite(d.neighbours))
    # the tracked protected point of follower_2: 1 m ahead, heading back at us (l = 0.1)
    np.testing.assert_allclose(d.neighbours[0, :2], [1.0 - OPTIONS.lookahead, 0.0], atol=1e-9)


@pytest.mark.parametrize('bad', ['frame', 'nan', 'stale'])
def test_a_near_neighbour_that_cannot_be_known_fails_safe_naming_it(bad):
    t = Team()
    for _ in range(3):
        assert t.step().action is Action.CONTROL
    rejected = {'frame': {'pose': NEAR, 'frame': 'odom'},
                'nan': {'pose': None, 'error': 'pose position: non-finite value'}}
    if bad in rejected:
        t.now += PERIOD
        t.ref(t.now - 2 * MS)
        kw = dict(rejected[bad])
        assert not t.neighbour('follower_2', kw.pop('pose'), **kw)[0]
        t.neighbour('follower_3', FAR)
        d = t.pose()
    else:   # follower_2 goes silent: stale after pose_timeout
        for _ in range(TIMEOUT // PERIOD):
            d = t.step(skip=('follower_2',))
            assert d.action is Action.CONTROL
        d = t.step(skip=('follower_2',))
    assert d.action is Action.ZERO
    assert 'neighbour follower_2' in d.reason and 'safety.range' in d.reason
    assert t.sup.mode is Mode.FAILSAFE and 'follower_2' in t.sup.message
    counts = t.nb.counts
    assert counts['rejected' if bad != 'stale' else 'stale'] == 1
    logs = [text for _level, text in t.nb.take_logs()]
    assert any('follower_2' in text for text in logs)
    assert t.nb.summary(t.now)['follower_2'] == ('stale' if bad == 'stale' else 'rejected')
    # good poses again: control resumes (the short fail-safe resumes by itself)
    assert t.step().action is Action.CONTROL


def test_an_unknown_far_neighbour_is_left_out_of_the_filter():
    t = Team()
    t.step()
    t.now += PERIOD
    t.ref(t.now - 2 * MS)
    t.neighbour('follower_2', NEAR)
    t.neighbour('follower_3', FAR, frame='odom')   # rejected, but 10 m away (range 3 m)
    d = t.pose()
    assert d.action is Action.CONTROL
    assert np.all(np.isfinite(d.neighbours[0])) and np.all(np.isnan(d.neighbours[1]))
    assert t.nb.counts['rejected'] == 1


def test_repeated_and_reordered_neighbour_poses_are_dropped_and_counted():
    nb = neighbours(('follower_2',))
    assert nb.on_pose('follower_2', T0, 'world', NEAR, T0, T0)
    assert not nb.on_pose('follower_2', T0, 'world', NEAR, T0, T0)
    assert not nb.on_pose('follower_2', T0 - PERIOD, 'world', NEAR, T0, T0)
    assert nb.counts == {'rejected': 0, 'repeated': 1, 'out_of_order': 1, 'stale': 0}
    future = T0 + 300 * MS   # beyond max_future_stamp of the node clock
    assert not nb.on_pose('follower_2', future, 'world', NEAR, T0, T0)
    assert nb.counts['rejected'] == 1 and 'future' in nb.error[0]


def test_the_tracker_estimates_a_moving_neighbour_and_extrapolates_to_the_pose_stamp():
    nb = neighbours(('follower_2',))
    for k in range(60):   # 0.5 m/s along x
        stamp = T0 + k * PERIOD
        nb.on_pose('follower_2', stamp, 'world', np.array([0.01 * k, 2.0, 0.0]), stamp, stamp)
    gate = nb.check(stamp + PERIOD // 2, OWN)
    c = gate.points[0]
    assert c[2] == pytest.approx(0.5, abs=0.02) and abs(c[3]) < 1e-9
    assert c[0] == pytest.approx(0.59 + 0.1 + 0.005, abs=2e-3)   # half a period ahead


def test_lockstep_waits_for_every_neighbour_pose_of_the_step():
    t = Team(lockstep=True)
    t.now += PERIOD
    stamp = t.now
    t.ref(stamp)
    assert t.pose(stamp).action is Action.IGNORE       # no neighbour pose of this step yet
    _ok, d = t.neighbour('follower_2', NEAR, stamp)
    assert d.action is Action.IGNORE
    _ok, d = t.neighbour('follower_3', FAR, stamp)     # the last one: the pose goes on
    assert d.action is Action.CONTROL and d.stamp_ns == stamp
    # next step: follower_3's pose of the step is lost; a re-send of our pose does not end
    # the wait (the simulator re-sends every robot's pose: follower_3's arrives then)
    stamp += PERIOD
    t.ref(stamp)
    t.neighbour('follower_2', NEAR, stamp)
    assert t.pose(stamp).action is Action.IGNORE
    assert t.pose(stamp).action is Action.IGNORE
    t.neighbour('follower_2', NEAR, stamp)   # its repeat: dropped
    _ok, d = t.neighbour('follower_3', FAR, stamp)
    assert d.action is Action.CONTROL and np.all(np.isfinite(d.neighbours))
    assert t.nb.counts['repeated'] == 1
    # a rejected neighbour pose of the step also ends the wait (then it is judged)
    stamp += PERIOD
    t.ref(stamp)
    t.neighbour('follower_2', NEAR, stamp, frame='odom')
    assert t.pose(stamp).action is Action.IGNORE
    _ok, d = t.neighbour('follower_3', FAR, stamp)
    assert d.action is Action.ZERO and 'neighbour follower_2' in d.reason


def test_scheduled_changes_start_at_their_leader_time():
    changes = ScheduledChanges([0.1, 0.3], [2.0, 1.5], [0.2, -0.2], 1.0)
    t = Team(changes=changes)
    starts = {}
    for _ in range(30):
        t.now += PERIOD
        leader = t.now - T0 - 5 * MS   # the leader started 5 ms after this follower
        t.ref(t.now, leader_ns=leader)
        t.neighbour('follower_2', FAR)
        t.neighbour('follower_3', FAR)
        d = t.pose()
        assert d.action is Action.CONTROL
        for k in d.changes:
            starts[k] = to_s(t.sup.leader_time_ns(t.now))
    assert sorted(starts) == [0, 1]
    assert 0.1 <= starts[0] < 0.1 + to_s(PERIOD) and 0.3 <= starts[1] < 0.3 + to_s(PERIOD)
    # change 1 started exactly at its own time, converted to the pose stamps' time line
    assert t.sup.schedule.t0 == pytest.approx(to_s(T0 + 5 * MS) + 0.3, abs=1e-9)
    assert tuple(t.sup.schedule.target) == (1.5, -0.2)
    assert any('formation change 1' in text for _l, text in t.sup.take_logs())


def test_without_neighbours_the_supervisor_is_unchanged():
    sup = FollowerSupervisor(LIMITS, 1.0, 0.5, 'world', False, T0, neighbours=neighbours(()))
    assert sup.neighbours is None
    sup.on_reference(T0 + PERIOD, 'world', reference(T0 + PERIOD), T0 + PERIOD, T0 + PERIOD)
    d = sup.on_pose(T0 + PERIOD, 'world', OWN, T0 + PERIOD, T0 + PERIOD)
    assert d.action is Action.CONTROL and d.neighbours is None and d.changes == ()


def test_a_team_stop_release_while_armed_sends_no_zero_voltages():
    # a guard that starts released publishes false on /team/estop: in lockstep a zero sent
    # then would be taken as the step's answer of a follower armed at start
    sup = FollowerSupervisor(LIMITS, 1.0, 0.5, 'world', True, T0)
    assert sup.armed and not sup.team_stop(False) and sup.armed
    assert sup.team_stop(True) and not sup.armed
    assert not sup.team_stop(True)   # already stopped: nothing new to send


def test_the_safety_and_neighbour_keys_are_documented_and_reported():
    from pathlib import Path
    from wmr_formation_ros.interface.diagnostics import (NEIGHBOUR_KEYS, neighbour_pairs,
                                                         SAFETY_KEYS, SafetyReport)
    doc = (Path(__file__).resolve().parents[1] / 'docs' / 'diagnostics.md').read_text()
    assert [k for k in SAFETY_KEYS + NEIGHBOUR_KEYS if f'`{k}`' not in doc] == []
    report = SafetyReport()
    assert report.pairs(False) == (('safety', 'off'),)
    assert report.pairs(True) == (('safety', 'idle'),)
    report.add('filtered', 0.25, np.inf, 1.5)
    report.add('braking', 0.5, 2.0, 3.0)
    pairs = dict(report.pairs(True))
    assert tuple(pairs) == SAFETY_KEYS
    assert pairs['safety'] == 'braking' and pairs['safety_min_margin_m'] == '0.25'
    assert (pairs['safety_filtered_steps'], pairs['safety_braking_steps']) == ('2', '1')
    nb = neighbours()
    nb.on_pose('follower_2', T0, 'odom', NEAR, T0, T0)
    pairs = dict(neighbour_pairs(nb.summary(T0), nb.counts))
    assert tuple(pairs) == NEIGHBOUR_KEYS
    assert pairs['neighbours'] == 'follower_2:waiting follower_3:waiting'
    assert pairs['neighbour_poses_rejected'] == '1'
