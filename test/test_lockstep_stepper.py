"""The lockstep simulator's stepping without ROS (supervision/lockstep.py, issue #20)."""

from wmr_formation_ros.supervision.lockstep import (Evidence, lacks, LockstepStepper,
                                                    RESEND_NS, silence_report, STALLED)

MS = 1_000_000
PERIOD = 20 * MS


def test_a_step_completes_when_every_robot_answered_once():
    s = LockstepStepper(3, PERIOD, steps=2, timeout_ns=5_000 * MS)
    assert s.begin(0) == 0
    assert not s.answered(0) and not s.answered(0)   # a repeated answer counts once
    assert not s.answered(2)
    assert s.answered(1)                              # the last one completes the step
    assert not s.answered(1)                          # nothing pending any more
    assert not s.advance() and s.stamp_ns == PERIOD
    s.begin(10 * MS)
    for i in range(3):
        s.answered(i)
    assert s.advance()                                # two steps: the run is over


def test_unanswered_poses_are_resent_then_the_step_times_out_naming_the_silent():
    s = LockstepStepper(3, PERIOD, steps=0, timeout_ns=1_000 * MS)
    s.begin(0)
    s.answered(1)
    assert s.tick(RESEND_NS // 2).resend == ()
    assert s.tick(RESEND_NS + 1).resend == (0, 2)     # re-sent to the silent ones only
    assert s.tick(RESEND_NS + 2).resend == ()         # not again at once
    tick = s.tick(1_000 * MS + 1)
    assert tick.timed_out == (0, 2) and not s.awaiting
    assert s.tick(2_000 * MS).timed_out == ()         # reported once
    assert not s.advance()                            # steps=0: until stopped


def test_a_robot_silent_for_give_up_ends_the_run_naming_only_the_silent_ones():
    s = LockstepStepper(3, PERIOD, steps=0, timeout_ns=1_000 * MS, give_up_ns=2_500 * MS)
    now = 0
    for _ in range(2):                       # robot 2 never answers: each step is held
        s.begin(now)
        s.answered(0), s.answered(1)
        assert s.tick(now + 1_000 * MS + 1).timed_out == (2,)
        s.advance()
        now += 1_000 * MS + 1
    s.begin(now)                             # robot 1 is late this step only
    s.answered(0)
    assert s.tick(now + 400 * MS).give_up == ()        # 2.4 s silent: not yet
    tick = s.tick(2_500 * MS)                          # 2.5 s since robot 2's first step
    assert tick.give_up == (2,) and tick.timed_out == () and tick.resend == ()
    assert s.silent_for_ns(2, 2_500 * MS) == 2_500 * MS and s.silent_for_ns(0, 0) == 0


def test_an_answer_restarts_the_silence_and_give_up_zero_holds_for_ever():
    s = LockstepStepper(2, PERIOD, steps=0, timeout_ns=1_000 * MS, give_up_ns=1_500 * MS)
    s.begin(0)
    s.answered(0)
    s.tick(1_000 * MS + 1)                   # robot 1 held once
    s.advance()
    s.begin(1_000 * MS + 1)
    s.answered(1)                            # ... then answers: its silence ends
    assert s.tick(2_000 * MS).give_up == () and s.silent_for_ns(1, 2_000 * MS) == 0
    forever = LockstepStepper(1, PERIOD, steps=0, timeout_ns=1_000 * MS, give_up_ns=0)
    forever.begin(0)
    assert forever.tick(10 ** 15).give_up == ()
    assert not forever.connecting(0) and not forever.connecting(10 ** 15)


def test_a_team_that_does_not_connect_within_give_up_ends_the_run():
    s = LockstepStepper(2, PERIOD, steps=0, timeout_ns=1_000 * MS, give_up_ns=3_000 * MS)
    assert not s.connecting(5_000 * MS)      # the clock starts at the first call
    assert not s.connecting(7_999 * MS)
    assert s.connecting(8_000 * MS)


def test_the_give_up_line_groups_the_silent_followers_by_what_they_lack():
    robots = ['follower_1', 'follower_2', 'follower_3', 'follower_4', 'follower_5']
    evidence = [Evidence(True, True, {'reference_publishers': '1', 'state': 'running'}),
                Evidence(True, True, {'reference_publishers': '0', 'state': 'waiting'}),
                Evidence(True, True, {'reference_publishers': '0', 'state': 'waiting'}),
                Evidence(False, False, None),
                Evidence(False, True, {})]
    line = silence_report(robots, [1, 2, 3, 4], evidence, 88, 88 * PERIOD, 30_000 * MS)
    assert line.startswith(STALLED) and '\n' not in line
    assert 'at step 88 (t = 1.76 s)' in line and 'lockstep_give_up = 30 s' in line
    assert '4 of 5 followers silent' in line and 'follower_1' not in line
    assert 'follower_2, follower_3: no reference' in line and 'never discovered' in line
    assert 'follower_4: never discovered' in line
    assert 'follower_5: no poses' in line
    assert lacks(evidence[0]).startswith('no reference covering the pose')
    assert lacks(evidence[1], leader_connected=False).startswith('no clock, no reference')
    assert lacks(Evidence(True, True, None)).startswith('no reference or no pose')
    assert lacks(Evidence(True, False, {})).startswith('no command path')
    start = silence_report(robots, [3], evidence, 0, 0, 5_000 * MS, starting=True)
    assert 'before step 0: the team did not connect' in start
