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

from ..interface.diagnostics import Mode, status_name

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


STOPPED_STATES = frozenset({Mode.FAILSAFE.value, Mode.DISARMED.value, Mode.FAULT.value})
FOLLOWER_SUFFIX = status_name('')   # '/follower_controller'


class TeamWatch:
    """
    Whether a running leader pauses because a follower of its team stopped (issue #19).

    A follower counts once it was seen controlling (``running``/``saturating``) since
    the leader (re)started (:meth:`restart`); when it then reports ``failsafe``,
    ``disarmed`` or ``fault``, :meth:`observe` returns the reason to pause.  A leader
    that moves on while one robot stands still drives the team into it.

    Parameters
    ----------
    robots : sequence of str, optional
        The team; empty: every follower on ``/diagnostics``.

    """

    def __init__(self, robots=()):
        self.robots = set(robots)
        self.controlling = set()

    def restart(self):
        """Forget who controlled: the leader (re)starts, followers count once they control."""
        self.controlling.clear()

    def _robot(self, name):
        if not name.endswith(FOLLOWER_SUFFIX):
            return None
        robot = name[:-len(FOLLOWER_SUFFIX)]
        return robot if not self.robots or robot in self.robots else None

    def observe(self, name, state, message=''):
        """Record one follower status; return why the leader must pause, else None."""
        robot = self._robot(name)
        if robot is None:
            return None
        if state in READY_STATES:
            self.controlling.add(robot)
            return None
        if state in STOPPED_STATES and robot in self.controlling:
            self.controlling.discard(robot)
            return f'{robot} stopped ({message or state})'
        return None
