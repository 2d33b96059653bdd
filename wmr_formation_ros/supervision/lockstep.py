"""
The lockstep simulator's stepping decisions, ROS-free (issue #20).

A lockstep step ``k`` publishes ``/clock`` = ``k * control_period`` and every robot's
pose, then waits until every follower answered with its voltages; then the plant
advances one period and step ``k + 1`` begins.  :class:`LockstepStepper` keeps the step
number, who has not answered yet, when an unanswered pose is sent again (a best-effort
pose can be lost, typically right after discovery; a follower that already answered
ignores the repeat) and when the step gives up waiting (``lockstep_timeout``: the plant
then advances on the held voltages and the node logs the silent followers).  Times are
integer nanoseconds of a steady clock.
"""

from dataclasses import dataclass

RESEND_NS = 200_000_000   # re-send unanswered poses after 0.2 s


@dataclass(frozen=True)
class Tick:
    """What the node does on a watch tick of a running step."""

    resend: tuple = ()          # robot indices whose pose is sent again
    timed_out: tuple = ()       # robot indices that did not answer within the timeout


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

    """

    def __init__(self, n, period_ns, steps, timeout_ns, resend_ns=RESEND_NS):
        self.n, self.period_ns = int(n), int(period_ns)
        self.steps, self.timeout_ns, self.resend_ns = int(steps), int(timeout_ns), int(resend_ns)
        self.k = 0
        self.awaiting = set()
        self.deadline_ns = self.resend_at_ns = None

    @property
    def stamp_ns(self):
        """Stamp (simulated time) of the current step, ns."""
        return self.k * self.period_ns

    def begin(self, now_ns):
        """Start the current step at ``now_ns``: every robot's answer is pending."""
        self.awaiting = set(range(self.n))
        self.deadline_ns = int(now_ns) + self.timeout_ns
        self.resend_at_ns = int(now_ns) + self.resend_ns
        return self.stamp_ns

    def answered(self, i):
        """Robot ``i`` answered; return whether the step is now complete (advance it)."""
        if i not in self.awaiting:
            return False
        self.awaiting.discard(i)
        return not self.awaiting

    def tick(self, now_ns):
        """Return the :class:`Tick` at ``now_ns``: poses to re-send, a time-out."""
        if not self.awaiting:
            return Tick()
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
