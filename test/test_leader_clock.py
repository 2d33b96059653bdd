"""The virtual leader's time without ROS (supervision/leader_clock.py, issue #20)."""

from wmr_formation_ros.supervision.leader_clock import LeaderClock

MS = 1_000_000
PERIOD = 20 * MS


def test_real_time_stands_still_until_started_and_while_paused():
    c = LeaderClock(False, PERIOD)
    assert not c.running and c.time(5_000 * MS) == 0
    assert c.start(1_000 * MS) and not c.start(1_100 * MS)   # already running
    assert c.time(1_500 * MS) == 500 * MS
    assert c.pause(2_000 * MS) and not c.pause(2_100 * MS)
    assert c.time(9_000 * MS) == 1_000 * MS                  # paused: no time passes
    c.start(10_000 * MS)
    assert c.time(10_250 * MS) == 1_250 * MS
    c.reset()
    assert not c.running and c.time(20_000 * MS) == 0


def test_lockstep_time_is_the_clock_and_the_reference_runs_one_step_ahead():
    c = LeaderClock(True, PERIOD)
    assert c.running and c.time(0) == 0
    assert c.tick(0) == [0, PERIOD]                 # first tick: t_0 and t_1
    assert c.tick(PERIOD) == [2 * PERIOD]           # then only t_{k+1}
    assert c.time(123) == PERIOD                    # the progress display reads this
    assert c.tick(PERIOD) == [] and c.tick(0) == []  # repeated or older ticks: nothing
    assert c.tick(10 * PERIOD) == [10 * PERIOD, 11 * PERIOD]   # a jump: t_k too
    assert c.time(0) == 10 * PERIOD
