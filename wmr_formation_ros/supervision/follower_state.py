"""
The follower's one state: may it command voltages, can its inputs be trusted; no ROS.

:class:`FollowerState` is an immutable value that the
:class:`~.supervisor.FollowerSupervisor` replaces on every transition (it replaced the
flags ``failsafe``, ``failsafe_since``, ``ready``, ``faulted``, ``disarm_reason`` and
``Arming.armed``).  It has two parts, because the follower's modes are the product of
two independent questions, each with its own events:

========================  ===============================================================
:class:`Authority`        may the follower command voltages?
========================  ===============================================================
``DISARMED``              no: zero voltages until ``~/arm`` (the start unless
                          ``arm_on_start``); ``reason`` says why it was disarmed
``ARMED``                 yes, while its inputs are ``READY``
``FAULTED``               no: a latched fault (``reason``), cleared only by ``~/arm``
========================  ===============================================================

========================  ===============================================================
:class:`Inputs`           can the newest inputs be trusted?
========================  ===============================================================
``WAITING``               not yet: no pose accepted yet, or the safety filter waits for a
                          neighbour; not a fail-safe
``FAILSAFE``              no: an input was rejected or timed out, or two leaders publish
                          (``reason``, and ``since_ns``: node time it began)
``READY``                 yes: the newest pose and reference passed every check
========================  ===============================================================

Transitions (each a function here; the supervisor decides when):

==========================  =====================  =======================================
event                       from                   to
==========================  =====================  =======================================
:func:`accept` (good pose)  any inputs             ``READY`` (the fail-safe ends)
:func:`reject` (bad input,  any inputs             ``FAILSAFE`` (``since_ns`` kept while
time-out, two leaders)                             the fail-safe lasts)
:func:`wait` (neighbour     ``READY``              ``WAITING``
not heard yet)              ``WAITING``,           unchanged (waiting does not end a
                            ``FAILSAFE``           fail-safe)
:func:`arm` (``~/arm``,     ``DISARMED``,          ``ARMED`` (clears the fault)
only when ``READY`` and     ``FAULTED``
no team stop)
:func:`disarm` (``~/disarm``,  ``ARMED``           ``DISARMED`` with the reason
team stop, resume window,   ``DISARMED``           unchanged (the first reason stays)
leader restart)             ``FAULTED``            unchanged (the fault stays latched)
:func:`fault`               any authority          ``FAULTED`` with the reason
==========================  =====================  =======================================

A flat enum of the combinations would have eight reachable members (``FAULTED`` with
inputs ``WAITING`` and ``FAILSAFE`` act alike) and every event would need a row per
member; the two parts keep each rule in one row.  What is not a mode stays a fact of
the supervisor: the team stop (``team_stopped``) is a latch that coexists with
``DISARMED`` and ``FAULTED`` (it only refuses :func:`arm`), ``started`` says the
controller ran once (a resume needs it), ``publisher_error`` is the condition "more than
one leader" that keeps failing the inputs while it lasts, and the diagnostics' ``Mode``
reports the newest event (``running``/``saturating`` come from the controlled step).
"""

from dataclasses import dataclass, replace
from enum import Enum


class Authority(Enum):
    """May the follower command voltages (see the module documentation)."""

    DISARMED = 'disarmed'
    ARMED = 'armed'
    FAULTED = 'faulted'


class Inputs(Enum):
    """Can the follower's newest inputs be trusted (see the module documentation)."""

    WAITING = 'waiting'
    FAILSAFE = 'failsafe'
    READY = 'ready'


@dataclass(frozen=True)
class FollowerState:
    """
    The follower's state: its :class:`Authority` and its :class:`Inputs`.

    Parameters
    ----------
    authority : Authority
        May it command voltages.
    inputs : Inputs
        Can its inputs be trusted.
    reason : str or None
        Why it is ``DISARMED`` (None at start) or ``FAULTED``.
    failsafe : str or None
        Why its inputs are ``FAILSAFE`` (None otherwise).
    since_ns : int or None
        Node time the current fail-safe began, ns (None: not failing, or unknown).

    """

    authority: Authority = Authority.DISARMED
    inputs: Inputs = Inputs.WAITING
    reason: str = None
    failsafe: str = None
    since_ns: int = None

    @property
    def armed(self):
        """Return whether it may command voltages (``ARMED``)."""
        return self.authority is Authority.ARMED

    @property
    def faulted(self):
        """Return the latched fault's reason, None unless ``FAULTED``."""
        return self.reason if self.authority is Authority.FAULTED else None

    @property
    def ready(self):
        """Return whether its newest inputs passed every check (``READY``: may arm)."""
        return self.inputs is Inputs.READY


def start(armed):
    """Return the state at start-up: ``ARMED`` (``arm_on_start``) or ``DISARMED``, ``WAITING``."""
    return FollowerState(Authority.ARMED if armed else Authority.DISARMED)


def accept(state):
    """Take good inputs: ``READY``, the fail-safe (if any) is over."""
    return replace(state, inputs=Inputs.READY, failsafe=None, since_ns=None)


def reject(state, reason, now_ns):
    """Fail safe: the inputs failed with ``reason`` at node time ``now_ns``: ``FAILSAFE``."""
    since = state.since_ns if state.inputs is Inputs.FAILSAFE and state.since_ns is not None \
        else now_ns
    return replace(state, inputs=Inputs.FAILSAFE, failsafe=reason, since_ns=since)


def wait(state):
    """Wait for what is missing (a neighbour) with good inputs: no longer ``READY``."""
    return replace(state, inputs=Inputs.WAITING) if state.ready else state


def arm(state):
    """Arm (the caller checked :attr:`FollowerState.ready`): ``ARMED``, a fault cleared."""
    return replace(state, authority=Authority.ARMED, reason=None)


def disarm(state, reason):
    """Disarm an ``ARMED`` follower for ``reason``; any other state stays as it is."""
    return replace(state, authority=Authority.DISARMED, reason=reason) if state.armed \
        else state


def fault(state, reason):
    """Latch a fault: ``FAULTED`` with ``reason`` (a newer fault replaces it)."""
    return replace(state, authority=Authority.FAULTED, reason=reason)
