"""The real-time leader's start decision (supervision/ready.py), without DDS."""

import pytest

from wmr_formation_ros.interface.diagnostics import status_name
from wmr_formation_ros.supervision.ready import Readiness, TeamReadiness

S = 1_000_000_000


def test_waits_for_every_follower_then_starts():
    team = TeamReadiness(['follower_1', 'follower_2'], 30 * S, 0)
    assert team.decide(1 * S) is Readiness.WAITING
    team.observe(status_name('follower_1'), 'running')
    team.observe('someone_else/follower_controller', 'running')   # not of this team
    assert team.missing == ['follower_2']
    assert team.decide(2 * S) is Readiness.WAITING
    team.observe(status_name('follower_2'), 'waiting')
    assert team.decide(2 * S) is Readiness.WAITING
    team.observe(status_name('follower_2'), 'saturating')   # controls: has pose + reference
    assert team.decide(3 * S) is Readiness.READY


def test_a_follower_that_fails_again_is_not_ready():
    team = TeamReadiness(['follower_1'], 30 * S, 0)
    team.observe(status_name('follower_1'), 'running')
    team.observe(status_name('follower_1'), 'failsafe')
    assert team.decide(1 * S) is Readiness.WAITING and team.missing == ['follower_1']


def test_time_out_names_the_missing_followers_and_late_followers_still_start():
    team = TeamReadiness(['follower_1', 'follower_2', 'follower_3'], 10 * S, 5 * S)
    team.observe(status_name('follower_2'), 'running')
    team.observe(status_name('follower_3'), 'failsafe')
    assert team.decide(15 * S) is Readiness.WAITING
    assert team.decide(15 * S + 1) is Readiness.TIMED_OUT
    assert team.describe() == 'follower_1 (no diagnostics), follower_3 (failsafe)'
    team.observe(status_name('follower_1'), 'running')
    team.observe(status_name('follower_3'), 'running')
    assert team.decide(20 * S) is Readiness.READY


def test_a_team_has_followers():
    with pytest.raises(ValueError):
        TeamReadiness([], S, 0)


def test_the_leader_pauses_when_a_controlling_follower_stops():
    from wmr_formation_ros.supervision.ready import TeamWatch
    watch = TeamWatch(['follower_1', 'follower_2'])
    name = 'follower_1/follower_controller'
    assert watch.observe(name, 'disarmed') is None        # never controlled: no reason
    assert watch.observe(name, 'running') is None
    reason = watch.observe(name, 'failsafe', 'failsafe: no pose for 0.6 s')
    assert reason == 'follower_1 stopped (failsafe: no pose for 0.6 s)'
    assert watch.observe(name, 'failsafe') is None        # once per stop
    assert watch.observe('follower_9/follower_controller', 'running') is None   # not ours
    assert watch.observe('follower_9/follower_controller', 'fault') is None
    watch.observe(name, 'running')
    watch.restart()                                        # ~/start: count again
    assert watch.observe(name, 'fault') is None
    assert TeamWatch().observe('x/follower_controller', 'running') is None
    assert TeamWatch()._robot('virtual_leader') is None
