"""
The team guard's decisions without DDS: every violation, the latch, release and heartbeat.

Times are integer nanoseconds chosen by the test; the guard is given what the node
hands it after converting a message (a validated pose, the arrival of a command or
a heartbeat).
"""

import math

import pytest

from wmr_formation_ros.supervision.team_guard import (DEFAULTS, GuardLimits, Kind, State,
                                                      TeamGuard, tilt_of)

MS = 1_000_000
T0 = 1_000_000 * MS
ROBOTS = ('r1', 'r2', 'r3')
LEVEL = [0.0, 0.0, 0.0, 1.0]      # upright quaternion (x, y, z, w)
HOME = {'r1': (-1.0, 0.0), 'r2': (0.0, 0.0), 'r3': (1.0, 0.0)}
VIEW = {'arena.x': [-2.0, 2.0], 'arena.y': [-1.5, 1.5], 'guard.arena_margin': 0.1,
        'guard.min_distance': 0.4, 'guard.max_speed': 2.0, 'guard.jump_tolerance': 0.1,
        'guard.max_z': 0.3, 'guard.max_tilt': 0.35, 'guard.pose_timeout': 1.0,
        'guard.command_timeout': 0.5, 'heartbeat_timeout': 0.0}


def quaternion_rp(roll, pitch):
    """Quaternion (x, y, z, w) of roll, then pitch (zero yaw)."""
    cr, sr, cp, sp = math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), \
        math.sin(pitch / 2)
    return [sr * cp, cr * sp, -sr * sp, cr * cp]


class Team:
    """A guard, a test clock and the robots' positions (poses every 20 ms)."""

    def __init__(self, start_stopped=True, **overrides):
        self.now = T0
        self.stamp = T0
        self.places = dict(HOME)
        self.guard = TeamGuard(ROBOTS, GuardLimits.from_view({**VIEW, **overrides}), self.now,
                               start_stopped)

    def step(self, ms=20, robots=ROBOTS, z=0.0, q=LEVEL, commands=()):
        """Advance the clock and give a pose of each of ``robots`` (and commands)."""
        self.now += ms * MS
        self.stamp += ms * MS
        found = []
        for robot in robots:
            x, y = self.places[robot]
            found += self.guard.on_pose(robot, self.stamp, (x, y, z), q, self.now)
        for robot in commands:
            found += self.guard.on_command(robot, self.now)
        found += self.guard.tick(self.now)
        return found

    def ready(self):
        """Every robot seen in a good place, then released."""
        self.step()
        answer = self.guard.release(self.now)
        assert answer.success, answer.message
        return answer

    def move(self, robot, x, y, speed=1.0):
        """Drive ``robot`` to (x, y) at ``speed`` m/s in 20 ms steps (no jump)."""
        while True:
            px, py = self.places[robot]
            gap = math.hypot(x - px, y - py)
            if gap < 1e-9:
                return
            k = min(1.0, speed * 0.02 / gap)
            self.places[robot] = (px + k * (x - px), py + k * (y - py))
            self.step()


def kinds(guard):
    return {v.kind for v in guard.violations}


# -- the latch ----------------------------------------------------------------
def test_a_guard_starts_stopped_and_never_releases_by_itself():
    team = Team()
    assert team.guard.state is State.STOPPED and team.guard.cause is Kind.START
    assert team.guard.level() == 1   # WARN: stopped, not by a violation
    for _ in range(100):
        team.step()
    assert team.guard.stopped


def test_release_is_refused_until_every_robot_was_seen():
    team = Team()
    team.step(robots=('r1', 'r2'))
    answer = team.guard.release(team.now)
    assert not answer.success and 'no pose of r3 yet' in answer.message
    team.step()
    assert team.guard.release(team.now).success
    assert team.guard.state is State.RELEASED and team.guard.level() == 0


def test_release_while_released_and_stop_while_stopped_are_idempotent():
    team = Team()
    team.ready()
    revision = team.guard.revision
    assert team.guard.release(team.now).message == 'already released'
    assert team.guard.revision == revision
    assert team.guard.stop('by test', team.now).success
    assert team.guard.cause is Kind.REQUEST and team.guard.level() == 1
    again = team.guard.stop('again', team.now)
    assert again.success and again.message == 'already stopped: by test'
    assert team.guard.stops == 1


def test_a_stop_by_request_is_logged_once_and_released_on_request():
    team = Team()
    team.ready()
    team.guard.take_logs()
    team.guard.stop('stopped by /team/stop', team.now)
    for _ in range(10):
        team.step()
    logs = team.guard.take_logs()
    assert logs == [('warning', 'team stop: stopped by /team/stop')]
    assert team.guard.release(team.now).success


def test_start_released_when_asked():
    team = Team(start_stopped=False)
    assert not team.guard.stopped
    team.step()
    assert not team.guard.stopped


# -- every violation ----------------------------------------------------------
def test_two_robots_closer_than_min_distance_stop_the_team_naming_both():
    team = Team()
    team.ready()
    team.move('r2', -0.59, 0.0)
    assert not team.guard.stopped     # 0.41 m apart: min_distance is 0.4 m
    team.move('r2', -0.61, 0.0)
    assert team.guard.stopped and team.guard.cause is Kind.DISTANCE
    assert 'r1 and r2' in team.guard.reason and team.guard.level() == 2
    assert [v.robots for v in team.guard.violations] == [('r1', 'r2')]


def test_release_is_refused_while_the_robots_are_close_and_accepted_after():
    team = Team()
    team.ready()
    team.move('r2', -0.7, 0.0)
    assert team.guard.stopped
    answer = team.guard.release(team.now)
    assert not answer.success and 'r1 and r2 are' in answer.message
    assert team.guard.stopped
    team.move('r2', 0.0, 0.0)
    assert team.guard.release(team.now).success


@pytest.mark.parametrize('x, y', [(2.11, 0.0), (0.5, -1.61)])
def test_a_robot_outside_the_arena_and_its_margin_stops_the_team(x, y):
    team = Team()
    team.ready()
    team.places['r3'] = (2.09, 0.0) if x > 2 else (1.0, 0.0)
    team.move('r3', 2.09 if x > 2 else 0.5, 0.0 if x > 2 else -1.59)
    assert not team.guard.stopped     # inside the margin of 0.1 m
    team.move('r3', x, y)
    assert team.guard.stopped and team.guard.cause is Kind.ARENA and 'r3' in team.guard.reason
    assert not team.guard.release(team.now).success


def test_a_negative_margin_keeps_robots_off_the_edges():
    team = Team(**{'guard.arena_margin': -0.5})
    team.ready()
    team.move('r3', 1.55, 0.0)
    assert team.guard.stopped and team.guard.cause is Kind.ARENA


def test_a_pose_jump_stops_the_team_but_does_not_block_the_release():
    team = Team()
    team.ready()
    team.places['r1'] = (-1.0, 1.0)    # 1 m in 20 ms: a swapped rigid body
    team.step()
    assert team.guard.stopped and team.guard.cause is Kind.JUMP
    assert 'pose jump of r1: 1.000 m in 0.020 s' in team.guard.reason
    team.step()
    assert team.guard.release(team.now).success   # the event is over


def test_the_jump_threshold_grows_with_the_time_between_stamps():
    team = Team()
    team.ready()
    team.places['r1'] = (-1.0, 0.5)    # 0.5 m in 200 ms: 2 m/s * 0.2 s + 0.1 m = 0.5 allowed
    team.step(ms=200)
    assert not team.guard.stopped
    team.places['r1'] = (-1.0, 1.01)   # 0.51 m in 200 ms
    team.step(ms=200)
    assert team.guard.stopped and team.guard.cause is Kind.JUMP


def test_a_repeated_or_older_stamp_is_dropped_not_checked():
    team = Team()
    team.ready()
    far = team.guard.on_pose('r1', team.stamp, (-1.0, 1.0, 0.0), LEVEL, team.now)
    assert far == [] and team.guard.dropped['r1'] == 1 and not team.guard.stopped


def test_a_lifted_robot_stops_the_team():
    team = Team()
    team.ready()
    team.step(robots=('r2',), z=0.31)
    assert team.guard.stopped and team.guard.cause is Kind.HEIGHT


@pytest.mark.parametrize('roll, pitch', [(0.4, 0.0), (0.0, -0.4), (math.pi, 0.0)])
def test_a_tilted_or_flipped_robot_stops_the_team(roll, pitch):
    team = Team()
    team.ready()
    team.step(robots=('r2',), q=quaternion_rp(roll, pitch))
    assert team.guard.stopped and team.guard.cause is Kind.TILT
    assert not team.guard.release(team.now).success
    team.step()
    assert team.guard.release(team.now).success


def test_tilt_is_at_least_roll_and_pitch_and_ignores_yaw():
    assert tilt_of(LEVEL) == 0.0
    assert tilt_of([0.0, 0.0, math.sin(1.0), math.cos(1.0)]) == pytest.approx(0.0)
    assert tilt_of(quaternion_rp(0.3, 0.0)) == pytest.approx(0.3)
    assert tilt_of(quaternion_rp(0.3, 0.2)) >= 0.3
    assert tilt_of(quaternion_rp(math.pi, 0.0)) == pytest.approx(math.pi)


def test_a_lost_pose_stops_a_released_team_and_blocks_the_release():
    team = Team()
    team.ready()
    for _ in range(49):
        team.step(robots=('r1', 'r2'))   # 0.98 s without a pose of r3
    assert not team.guard.stopped
    team.step(ms=40, robots=('r1', 'r2'))
    assert team.guard.stopped and team.guard.cause is Kind.POSE and 'r3' in team.guard.reason
    assert not team.guard.release(team.now).success
    team.step()
    assert team.guard.release(team.now).success


def test_a_source_that_restarts_with_older_stamps_is_accepted_after_the_pose_timeout():
    team = Team()
    team.ready()
    team.stamp -= 60_000 * MS            # the mocap's clock went back a minute
    for _ in range(60):
        team.step()
    assert team.guard.cause is Kind.POSE   # stopped: no pose accepted for 1 s
    assert team.guard.release(team.now).success   # then the new time line is accepted


def test_a_follower_that_had_published_and_went_silent_stops_the_team_naming_it():
    team = Team()
    team.ready()
    for _ in range(10):
        team.step(commands=ROBOTS)
    for _ in range(25):
        team.step(commands=('r1', 'r3'))   # 0.5 s without r2's wheel_voltages
    assert not team.guard.stopped
    team.step(commands=('r1', 'r3'))
    assert team.guard.stopped and team.guard.cause is Kind.SILENT
    assert 'follower r2 silent' in team.guard.reason
    assert not team.guard.release(team.now).success
    team.step(commands=ROBOTS)
    assert team.guard.release(team.now).success


def test_a_follower_never_heard_of_is_not_a_violation():
    team = Team()
    team.ready()
    for _ in range(100):
        team.step(commands=('r1',))
    assert not team.guard.stopped


# -- the heartbeat ------------------------------------------------------------
def test_the_heartbeat_is_off_by_default():
    assert DEFAULTS['heartbeat_timeout'] == 0.0
    team = Team(start_stopped=False)
    for _ in range(500):
        team.step()
    assert not team.guard.stopped


def test_with_the_heartbeat_enabled_release_needs_one_and_its_loss_stops_the_team():
    team = Team(heartbeat_timeout=0.5)
    team.step()
    answer = team.guard.release(team.now)
    assert not answer.success and 'no operator heartbeat yet' in answer.message
    team.guard.on_heartbeat(team.now)
    assert team.guard.release(team.now).success
    for k in range(50):
        team.step()
        if k % 10 == 0:
            team.guard.on_heartbeat(team.now)   # every 0.2 s
    assert not team.guard.stopped
    for _ in range(26):
        team.step()                             # 0.52 s without a heartbeat
    assert team.guard.stopped and team.guard.cause is Kind.HEARTBEAT
    assert 'operator heartbeat lost' in team.guard.reason
    answer = team.guard.release(team.now)
    assert not answer.success and 'heartbeat' in answer.message
    team.guard.on_heartbeat(team.now)
    assert team.guard.release(team.now).success


def test_a_released_guard_without_any_heartbeat_stops_after_the_timeout():
    team = Team(start_stopped=False, heartbeat_timeout=0.5)
    for _ in range(25):
        team.step()
    assert not team.guard.stopped
    team.step()
    assert team.guard.cause is Kind.HEARTBEAT and 'no operator heartbeat' in team.guard.reason


# -- reporting ----------------------------------------------------------------
def test_a_violation_while_stopped_keeps_the_reason_and_is_logged_once():
    team = Team()
    team.ready()
    team.guard.stop('by test', team.now)
    team.guard.take_logs()
    revision = team.guard.revision
    team.move('r2', -0.7, 0.0)
    for _ in range(20):
        team.step()
    assert team.guard.reason == 'by test' and team.guard.level() == 1
    assert kinds(team.guard) == {Kind.DISTANCE} and team.guard.revision > revision
    logs = team.guard.take_logs()
    assert len(logs) == 1 and logs[0][0] == 'warning' and 'r1 and r2' in logs[0][1]


def test_the_latch_is_logged_once_with_its_reason():
    team = Team()
    team.ready()
    team.guard.take_logs()
    team.step(robots=('r2',), z=1.0)
    for _ in range(20):
        team.step(robots=('r2',), z=1.0)
    logs = team.guard.take_logs()
    assert logs == [('error', f'team stop: {team.guard.reason}')]
    assert 'r2 at z = 1.000 m' in team.guard.reason


def test_revision_changes_with_the_state_only_when_something_changes():
    team = Team()
    team.step()
    revision = team.guard.revision
    team.step()
    assert team.guard.revision == revision
    team.guard.release(team.now)
    assert team.guard.revision == revision + 1


# -- parameters ---------------------------------------------------------------
@pytest.mark.parametrize('change, name', [
    ({'arena.x': [2.0, -2.0]}, 'arena.x'),
    ({'arena.y': [0.0]}, 'arena.y'),
    ({'arena.x': [0.0, float('nan')]}, 'arena.x'),
    ({'guard.min_distance': -0.1}, 'guard.min_distance'),
    ({'guard.pose_timeout': 0.0}, 'guard.pose_timeout'),
    ({'guard.max_tilt': 4.0}, 'guard.max_tilt'),
    ({'heartbeat_timeout': 'often'}, 'heartbeat_timeout'),
    ({'guard.arena_margin': -1.0, 'arena.y': [-0.5, 0.5]}, 'guard.arena_margin'),
])
def test_bad_parameters_are_refused_naming_them(change, name):
    with pytest.raises(ValueError, match=f"'{name}'"):
        GuardLimits.from_view({**VIEW, **change})


def test_robots_must_be_unique_names():
    limits = GuardLimits.from_view(VIEW)
    for robots in ([], ['a', 'a'], ['a', ''], 'a'):
        with pytest.raises(ValueError, match="'robots'"):
            TeamGuard(robots, limits, T0)
