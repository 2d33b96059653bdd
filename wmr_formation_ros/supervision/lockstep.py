"""
The lockstep simulator's stepping decisions, ROS-free (issue #20).

A lockstep step ``k`` publishes ``/clock`` = ``k * control_period`` and every robot's
pose, then waits until every follower answered with its voltages; then the plant
advances one period and step ``k + 1`` begins.  :class:`LockstepStepper` keeps the step
number, who has not answered yet, when an unanswered pose is sent again (a best-effort
pose can be lost, typically right after discovery; a follower that already answered
ignores the repeat), when the step stops waiting (``lockstep_timeout``: the plant
then advances on the held voltages and the node logs the silent followers) and when
the run gives up (issue #21): a robot that has not answered for ``give_up_ns``
(``lockstep_give_up``; over successive held steps, or a team that never connects)
ends the run, with one line that :func:`silence_report` words from what the node
knows of each silent robot.  Times are integer nanoseconds of a steady clock.
"""

from dataclasses import dataclass

RESEND_NS = 200_000_000   # re-send unanswered poses after 0.2 s
EXIT_STALLED = 3          # exit status of a simulator whose lockstep run gave up
STALLED = 'lockstep stalled'   # how that one line begins (the bringup prints it alone)


@dataclass(frozen=True)
class Tick:
    """What the node does on a watch tick of a running step."""

    resend: tuple = ()          # robot indices whose pose is sent again
    timed_out: tuple = ()       # robot indices that did not answer within the timeout
    give_up: tuple = ()         # robot indices silent for give_up_ns: end the run


class LockstepStepper:
    """
    Step number, pending answers and deadlines of a lockstep run.

    Parameters
    ----------
    n : int
        Number of robots.
    period_ns : int
        Control period, ns.
    steps : int
        Steps of the run (0: until stopped).
    timeout_ns : int
        How long a step waits for every answer, ns.
    resend_ns : int
        After how long unanswered poses are sent again, ns.
    give_up_ns : int
        How long a robot may stay without answering (over successive steps, each held
        after ``timeout_ns``) before the run ends, ns; 0: never (hold for ever).

    """

    def __init__(self, n, period_ns, steps, timeout_ns, resend_ns=RESEND_NS, give_up_ns=0):
        self.n, self.period_ns = int(n), int(period_ns)
        self.steps, self.timeout_ns, self.resend_ns = int(steps), int(timeout_ns), int(resend_ns)
        self.give_up_ns = int(give_up_ns)
        self.k = 0
        self.awaiting = set()
        self.deadline_ns = self.resend_at_ns = None
        # since when each robot has not answered (start of its oldest unanswered step)
        self.silent_since = [None] * self.n
        self.connect_since = None

    @property
    def stamp_ns(self):
        """Stamp (simulated time) of the current step, ns."""
        return self.k * self.period_ns

    def begin(self, now_ns):
        """Start the current step at ``now_ns``: every robot's answer is pending."""
        self.awaiting = set(range(self.n))
        self.silent_since = [int(now_ns) if t is None else t for t in self.silent_since]
        self.deadline_ns = int(now_ns) + self.timeout_ns
        self.resend_at_ns = int(now_ns) + self.resend_ns
        return self.stamp_ns

    def answered(self, i):
        """Robot ``i`` answered; return whether the step is now complete (advance it)."""
        if i not in self.awaiting:
            return False
        self.awaiting.discard(i)
        self.silent_since[i] = None
        return not self.awaiting

    def silent_for_ns(self, i, now_ns):
        """How long robot ``i`` has not answered at ``now_ns`` (0 if it answered), ns."""
        since = self.silent_since[i]
        return 0 if since is None else int(now_ns) - since

    def connecting(self, now_ns):
        """
        Note that the team is not connected yet at ``now_ns``; return whether to give up.

        The first call starts the clock; a team that does not connect within
        ``give_up_ns`` ends the run (never with ``give_up_ns`` 0).
        """
        if self.connect_since is None:
            self.connect_since = int(now_ns)
        return bool(self.give_up_ns) and now_ns - self.connect_since >= self.give_up_ns

    def tick(self, now_ns):
        """Return the :class:`Tick` at ``now_ns``: poses to re-send, a time-out, giving up."""
        if not self.awaiting:
            return Tick()
        if self.give_up_ns:
            give_up = tuple(i for i in sorted(self.awaiting)
                            if self.silent_for_ns(i, now_ns) >= self.give_up_ns)
            if give_up:
                return Tick(give_up=give_up)
        resend = ()
        if now_ns > self.resend_at_ns:
            self.resend_at_ns = int(now_ns) + self.resend_ns
            resend = tuple(sorted(self.awaiting))
        if now_ns > self.deadline_ns:
            missing = tuple(sorted(self.awaiting))
            self.awaiting.clear()
            return Tick(resend, missing)
        return Tick(resend)

    def advance(self):
        """Go to the next step (the plant advanced); return whether the run is over."""
        self.k += 1
        return bool(self.steps) and self.k >= self.steps


@dataclass(frozen=True)
class Evidence:
    """
    What the simulator knows of one silent robot when its lockstep run gives up.

    ``pose_matched``: its pose topic has a subscription (the follower's);
    ``command_matched``: its ``wheel_voltages`` topic has a publisher; ``diagnostics``:
    the key values of its last ``/diagnostics`` status (None: none received), of which
    ``reference_publishers`` (publishers its ``/leader/reference`` subscription matched)
    says whether it found the leader.
    """

    pose_matched: bool
    command_matched: bool
    diagnostics: dict = None


def lacks(evidence, leader_connected=True):
    """
    Return what a silent robot lacks, in words, from its :class:`Evidence`.

    ``leader_connected``: the leader is matched on ``/clock`` and publishes
    ``/leader/reference`` in the simulator's view (else the whole team lacks references).
    """
    diagnostics = evidence.diagnostics
    if not evidence.pose_matched and not evidence.command_matched and diagnostics is None:
        return 'never discovered (no pose subscription, no command publisher, no diagnostics)'
    if not evidence.pose_matched:
        return 'no poses (its pose subscription is not matched)'
    if not evidence.command_matched:
        return 'no command path (its wheel_voltages publisher is not matched)'
    if not leader_connected:
        return 'no clock, no reference (the leader is not matched on /clock or /leader/reference)'
    if diagnostics is None:
        return 'no reference or no pose (matched, but no diagnostics from it)'
    if diagnostics.get('reference_publishers') == '0':
        return 'no reference (its /leader/reference subscription matched no publisher: the ' \
               'leader was never discovered)'
    state = diagnostics.get('state', '?')
    return f'no reference covering the pose (leader matched; its state: {state})'


def silence_report(robots, silent, evidence, step, stamp_ns, give_up_ns,
                   leader_connected=True, starting=False):
    """
    Return the one line that ends a lockstep run that gave up.

    Parameters
    ----------
    robots : sequence of str
        Every robot's name.
    silent : sequence of int
        Indices of the silent robots.
    evidence : sequence of Evidence
        One per robot (indexed as ``robots``).
    step : int
        The step that could not complete.
    stamp_ns : int
        Its stamp (simulated time), ns.
    give_up_ns : int
        ``lockstep_give_up``, ns.
    leader_connected : bool
        See :func:`lacks`.
    starting : bool
        The team never connected (no step was taken).

    Returns
    -------
    str
        ``lockstep stalled ...``: the silent robots grouped by what they lack.

    """
    groups = {}
    for i in silent:
        groups.setdefault(lacks(evidence[i], leader_connected), []).append(robots[i])
    what = '; '.join(f'{", ".join(names)}: {reason}' for reason, names in groups.items())
    when = ('before step 0: the team did not connect' if starting else
            f'at step {step} (t = {stamp_ns * 1e-9:.2f} s)')
    return (f'{STALLED} {when} within lockstep_give_up = {give_up_ns * 1e-9:g} s: '
            f'{len(silent)} of {len(robots)} followers silent: {what}; ending the run')
