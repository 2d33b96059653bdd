"""The lockstep simulator's stepping without ROS (supervision/lockstep.py, issue #20)."""

from wmr_formation_ros.supervision.lockstep import LockstepStepper, RESEND_NS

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
