"""
Team readiness: may a real-time leader start moving?  No ROS import.

A follower is *ready* when its ``/diagnostics`` state (docs/diagnostics.md) says it
controls, i.e. it has poses and the (held) leader reference: ``running`` or
``saturating``.  :class:`TeamReadiness` collects the newest state of every follower
of the team and decides, at integer-nanosecond times of the node clock, whether the
leader starts (:attr:`Readiness.READY`), keeps waiting, or has waited longer than its
time-out (:attr:`Readiness.TIMED_OUT`: the caller reports :attr:`TeamReadiness.missing`
and keeps holding; followers that become ready later still start the team).
"""

from enum import Enum

from ..diagnostics import Mode, status_name

READY_STATES = frozenset({Mode.RUNNING.value, Mode.SATURATING.value})


class Readiness(Enum):
    """What the leader does now."""

    WAITING = 'waiting'
    READY = 'ready'
    TIMED_OUT = 'timed out'


class TeamReadiness:
    """
    Newest diagnostics state of each follower of a team, and the start decision.

    Parameters
    ----------
    robots : sequence of str
        Robot names (namespaces) of the followers that must be ready.
    timeout_ns : int
        ns after ``start_ns`` after which :meth:`decide` reports a time-out.
    start_ns : int
        ns, node-clock time at which the waiting began.

    """

    def __init__(self, robots, timeout_ns, start_ns):
        self.robots = list(robots)
        if not self.robots:
            raise ValueError('a team needs at least one follower')
        self.by_status = {status_name(r): r for r in self.robots}
        self.states = dict.fromkeys(self.robots)
        self.timeout_ns = int(timeout_ns)
        self.start_ns = int(start_ns)

    def observe(self, name, state):
        """Record the ``state`` of the diagnostics status ``name`` (others are ignored)."""
        robot = self.by_status.get(name)
        if robot is not None:
            self.states[robot] = state

    @property
    def missing(self):
        """Followers not ready now, in team order."""
        return [r for r in self.robots if self.states[r] not in READY_STATES]

    def decide(self, now_ns):
        """Return the :class:`Readiness` at ``now_ns``."""
        if not self.missing:
            return Readiness.READY
        if now_ns - self.start_ns > self.timeout_ns:
            return Readiness.TIMED_OUT
        return Readiness.WAITING

    def describe(self):
        """One line: who is missing and in which state."""
        return ', '.join(f'{r} ({self.states[r] or "no diagnostics"})' for r in self.missing)
