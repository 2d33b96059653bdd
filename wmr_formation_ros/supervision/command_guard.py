"""
What the robot's command guard lets through to the motors: its decisions, ROS-free.

The ``command_guard`` node (:mod:`wmr_formation_ros.nodes.command_guard`) runs on each
robot between the follower and the motor driver (or ros2_control's
``forward_command_controller``).  :class:`CommandGuard` is given every incoming
command -- its stamp (``None`` for an unstamped ``Float64MultiArray``), the two
voltages ``(u_right, u_left)`` and, for a ``JointState``, the joint names -- and a
tick of the node's own timer, with two integer-nanosecond times: ``now_ns`` on the
node clock (what stamps are compared with: the robots' clocks must be synchronised,
chrony) and ``steady_ns`` on a steady clock (time-outs, the slew limit and log
throttling: a clock step of the synchronisation moves neither).  Each call answers
with a :class:`Output` (``None`` = publish nothing) and the guard's rules are:

* **reject** (nothing is published, the previous output holds until the time-out): a
  command of the wrong length, with other joint names than ``joint_names``, with a
  position or velocity (a joint *state*, not a command) or with a non-finite value
  (those also *brake*: the output goes to zero at once, the sender is broken), and a
  stamped command that is **stale** (older than ``max_command_age`` against the node
  clock), **out of order** (stamp not after the last accepted one) or **from the
  future** (more than ``max_future_stamp`` ahead).  Rejections are counted per
  :class:`Reject` reason and logged once per burst, then throttled;
* **clamp** every output to ``[-voltage_limit, voltage_limit]``;
* **slew limit**: between two outputs the voltage moves by at most ``slew_rate`` V/s
  times the steady time between them (towards the newest accepted command, which the
  ticks keep approaching);
* **a zero command is a stop** (issue #19: every stop path ends at zero within two
  control periods): applied at once, not slew-limited, and never refused for its stamp
  (stale, out of order or future: a late stop is still a stop); it does not advance
  the order of the stamps, because a follower stamps the zeros of its watchdog and of a
  disarm with its own clock rather than with a pose's stamp;
* **time-out**: once no command was accepted for ``command_timeout`` (steady clock,
  the time the command *arrived*), the output is **zero at once** -- not ramped down
  under the slew limit: a silent sender may be crashed or cut off, and a ramp would
  keep driving for ``voltage_limit / slew_rate`` seconds on a command nobody stands
  behind any more.  The next accepted command starts from zero under the slew limit.

Before the first accepted command the output is zero (:attr:`GuardState.WAITING`).
Unstamped input (``stamp_ns=None``) skips the stamp checks: only the time-out can
catch a late command then.
"""

from dataclasses import dataclass
from enum import Enum
import math

import numpy as np

from .validation import BurstLog, check_voltage_command
from ..core.timing import to_ns, to_s
from ..interface.diagnostics import ERROR, OK, WARN

WHEEL_JOINTS = ('right_wheel_joint', 'left_wheel_joint')   # default joint_names
INPUTS = ('stamped', 'unstamped')                         # values of parameter 'input'
THROTTLE_S = 5.0   # a continuing burst of rejections is logged again after this

# Defaults and upper bounds of the guard's parameters (seconds unless noted)
COMMAND_TIMEOUT = 0.1     # 5 periods of a 50 Hz follower
MAX_COMMAND_AGE = 0.1     # stamp age (pose measurement to guard) above which a command is stale
SLEW_RATE = 400.0         # V/s: 8 V per 20 ms period, 0 -> 24 V in 60 ms
RATE = 100.0              # Hz, the guard's own loop (time-out and output stream)
UPPER = {'command_timeout': 2.0, 'max_command_age': 2.0, 'max_future_stamp': 1.0,
         'slew_rate': 1.0e6, 'voltage_limit': 48.0, 'rate': 1000.0}


class Reject(Enum):
    """Why a command was rejected (the value is the counter's key in the diagnostics)."""

    MALFORMED = 'malformed'          # wrong length, joint names, position/velocity set
    NON_FINITE = 'non_finite'
    STALE = 'stale'                  # stamp older than max_command_age
    OUT_OF_ORDER = 'out_of_order'    # stamp not after the last accepted one
    FUTURE = 'future'                # stamp more than max_future_stamp ahead

    @property
    def brakes(self):
        """Whether the output goes to zero at once (a broken sender, not a late message)."""
        return self in (Reject.MALFORMED, Reject.NON_FINITE)


class GuardState(Enum):
    """What the guard is doing (key ``state`` of its diagnostics)."""

    WAITING = 'waiting'      # no command accepted yet: zero
    PASSING = 'passing'      # the newest accepted command, clamped and slew-limited
    TIMED_OUT = 'timed_out'  # no accepted command for command_timeout: zero
    BRAKING = 'braking'      # a malformed or non-finite command: zero until a good one

    @property
    def level(self):
        """``DiagnosticStatus`` level of this state."""
        return ERROR if self in (GuardState.TIMED_OUT, GuardState.BRAKING) else OK


class CommandError(ValueError):
    """A command that cannot be used; :attr:`kind` is its :class:`Reject` reason."""

    def __init__(self, kind, message):
        super().__init__(message)
        self.kind = kind


def check_command(values, names=None, joint_names=WHEEL_JOINTS, position=(), velocity=()):
    """
    Return ``(Reject, reason)`` of an unusable command, else ``None``.

    Parameters
    ----------
    values : sequence of float
        The voltages ``(u_right, u_left)``, V.
    names : sequence of str or None
        Joint names of a ``JointState`` (``None``: unstamped input, no names).
    joint_names : sequence of str
        The two joint names the robot expects, right wheel first.
    position, velocity : sequence of float
        A ``JointState``'s other fields; a command leaves them empty.

    """
    if names is not None and tuple(names) != tuple(joint_names):
        return Reject.MALFORMED, f'joint names {list(names)}, expected {list(joint_names)}'
    if len(position) or len(velocity):
        return Reject.MALFORMED, ('position or velocity set: a joint state, not a voltage '
                                  'command (effort only)')
    reason = check_voltage_command(values)
    if reason is None:
        return None
    return (Reject.NON_FINITE if len(values) == 2 else Reject.MALFORMED), reason


@dataclass(frozen=True)
class GuardLimits:
    """The guard's parameters, times in integer nanoseconds."""

    command_timeout_ns: int
    max_command_age_ns: int
    max_future_ns: int
    slew_rate: float        # V/s
    voltage_limit: float    # V

    @classmethod
    def from_view(cls, view):
        """Build from a parameter view (seconds, volts); ValueError naming a bad parameter."""
        check_guard_parameters(view)
        return cls(to_ns(view['command_timeout']), to_ns(view['max_command_age']),
                   to_ns(view['max_future_stamp']), float(view['slew_rate']),
                   float(view['voltage_limit']))


def check_guard_parameters(view):
    """
    Raise ``ValueError`` naming the first unusable parameter of a guard's view.

    Time-outs, the slew rate, the voltage limit and the rate must be finite,
    positive (``max_future_stamp`` may be 0) and at most :data:`UPPER`; ``input``
    one of :data:`INPUTS`; ``joint_names`` two distinct non-empty names.
    """
    for name, upper in UPPER.items():
        value = view.get(name)
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ValueError(f'parameter {name!r} must be a number, got {value!r}') from None
        low_ok = value >= 0.0 if name == 'max_future_stamp' else value > 0.0
        if not (math.isfinite(value) and low_ok and value <= upper):
            sign = '>= 0' if name == 'max_future_stamp' else '> 0'
            raise ValueError(f'parameter {name!r} must be {sign} and <= {upper:g}, '
                             f'got {value!r}')
    if view.get('input') not in INPUTS:
        raise ValueError(f"parameter 'input' must be one of {', '.join(INPUTS)}, "
                         f"got {view.get('input')!r}")
    check_joint_names(view.get('joint_names'))


def check_joint_names(names):
    """Raise ``ValueError`` unless ``names`` are two distinct non-empty joint names."""
    names = list(names or ())
    usable = len(names) == 2 and len(set(names)) == 2 \
        and all(isinstance(n, str) and n for n in names)
    if not usable:
        raise ValueError("parameter 'joint_names' must be two distinct non-empty names "
                         f'(right wheel joint, left wheel joint), got {names!r}')


@dataclass(frozen=True)
class Output:
    """Voltages to publish now, and whether the hard limit or the slew limit bound them."""

    u: np.ndarray           # (2,) V, [u_right, u_left]
    clamped: bool = False
    slew_limited: bool = False


class CommandGuard:
    """
    The guard's state between commands and ticks (see the module docstring).

    Parameters
    ----------
    limits : GuardLimits
        Time-out, stamp tolerances, slew rate and voltage limit.
    joint_names : sequence of str
        Expected names of a stamped command, right wheel first.
    steady_ns : int
        Steady-clock time of the start (the output starts at zero there).

    """

    def __init__(self, limits, joint_names=WHEEL_JOINTS, steady_ns=0):
        self.limits = limits
        self.joint_names = tuple(joint_names)
        self.state = GuardState.WAITING
        self.target = np.zeros(2)          # newest accepted command, clamped
        self.output = np.zeros(2)          # last output
        self.output_ns = int(steady_ns)    # steady time of the last output
        self.last_stamp_ns = None          # stamp of the last accepted command
        self.last_accepted_ns = None       # steady time it arrived
        self.last_age_ns = None            # node clock minus its stamp on arrival
        self.counts = {'accepted': 0, 'timeouts': 0, 'clamped': 0, 'slew_limited': 0}
        self.counts.update({r.value: 0 for r in Reject})
        self.log = BurstLog(THROTTLE_S)
        self.logs = []                     # (level, text) for the node to write
        self.state_changed = False

    # -- inputs ----------------------------------------------------------------
    def on_command(self, stamp_ns, values, now_ns, steady_ns, names=None, position=(),
                   velocity=()):
        """
        Take one command; return the :class:`Output` to publish, or ``None`` (rejected).

        Parameters
        ----------
        stamp_ns : int or None
            ns, the command's stamp on the node clock's time line; ``None``: unstamped.
        values : sequence of float
            ``(u_right, u_left)``, V.
        now_ns : int
            ns, node clock at arrival (compared with the stamp).
        steady_ns : int
            ns, steady clock at arrival (time-out, slew limit, log throttling).
        names, position, velocity
            The ``JointState`` fields, see :func:`check_command`.

        Notes
        -----
        A malformed or non-finite command brakes: its answer is a zero output.

        """
        problem = check_command(values, names, self.joint_names, position, velocity)
        # a well-formed zero command is a stop: never refused for its stamp, never
        # slew-limited, and it does not move the order of the stamps (a follower stamps
        # the zeros of its watchdog and of a disarm with its clock, not a pose's stamp)
        stop = problem is None and not np.any(np.asarray(values, dtype=float))
        if problem is None and stamp_ns is not None and not stop:
            problem = self._stamp_problem(int(stamp_ns), int(now_ns))
        if problem is not None:
            return self.reject(problem[0], problem[1], steady_ns)
        ended = self.log.accept()
        if ended:
            self.logs.append(('info', f'commands accepted again after {ended} rejected'))
        if self.state is GuardState.TIMED_OUT:
            self.logs.append(('info', 'commands again after the time-out: output follows '
                              'them under the slew limit'))
        self.counts['accepted'] += 1
        self.last_accepted_ns = int(steady_ns)
        if stamp_ns is not None and not stop:
            self.last_stamp_ns = int(stamp_ns)
            self.last_age_ns = int(now_ns) - int(stamp_ns)
        if stop:
            self.target = np.zeros(2)
            self._zero(steady_ns)
            self._set_state(GuardState.PASSING)
            return Output(self.output.copy(), False, False)
        u = np.asarray(values, dtype=float)
        limit = self.limits.voltage_limit
        self.target = np.clip(u, -limit, limit)
        self._set_state(GuardState.PASSING)
        return self._emit(steady_ns, clamped=bool(np.any(np.abs(u) > limit)))

    def reject(self, kind, reason, steady_ns):
        """
        Count and log (throttled) a rejected command of :class:`Reject` ``kind``.

        Returns the zero :class:`Output` when the rejection brakes, else ``None``.
        """
        self.counts[kind.value] += 1
        brakes = kind.brakes
        if self.log.reject(int(steady_ns)):
            then = 'braking (zero voltages)' if brakes else 'previous command held'
            self.logs.append(('warning', f'command rejected ({kind.value}): {reason}; '
                              f'{then} [{self.rejected()} rejected so far]'))
        if not brakes:
            return None
        self.target = np.zeros(2)
        self._set_state(GuardState.BRAKING)
        return self._zero(steady_ns)

    def tick(self, steady_ns):
        """
        One step of the guard's own loop: the :class:`Output` to publish now.

        Zero once no command was accepted for ``command_timeout`` (at once, no ramp);
        otherwise the output moves on towards the newest accepted command.
        """
        steady_ns = int(steady_ns)
        if self.state is GuardState.PASSING \
                and steady_ns - self.last_accepted_ns >= self.limits.command_timeout_ns:
            silent = to_s(steady_ns - self.last_accepted_ns)
            self.counts['timeouts'] += 1
            self.target = np.zeros(2)
            self._set_state(GuardState.TIMED_OUT)
            self.logs.append(('warning', f'command time-out: no accepted command for '
                              f'{silent * 1e3:.1f} ms (command_timeout '
                              f'{to_s(self.limits.command_timeout_ns) * 1e3:g} ms): zero '
                              'voltages'))
        if self.state is not GuardState.PASSING:
            return self._zero(steady_ns)
        return self._emit(steady_ns)

    # -- reading -------------------------------------------------------------
    def silent_ns(self, steady_ns):
        """Return ns since the last accepted command arrived (``None`` before the first)."""
        return None if self.last_accepted_ns is None else int(steady_ns) - self.last_accepted_ns

    def take_logs(self):
        """Return and clear the collected ``(level, text)`` log lines."""
        logs, self.logs = self.logs, []
        return logs

    def take_state_change(self):
        """Return whether the state changed since the last call (and clear the flag)."""
        changed, self.state_changed = self.state_changed, False
        return changed

    def level(self, rejected_since=0):
        """Diagnostics level: the state's, at least WARN after ``rejected_since`` rejects."""
        return max(self.state.level, WARN if rejected_since else OK)

    def rejected(self):
        """Total number of rejected commands."""
        return sum(self.counts[r.value] for r in Reject)

    # -- internals -------------------------------------------------------------
    def _stamp_problem(self, stamp_ns, now_ns):
        lim = self.limits
        age = now_ns - stamp_ns
        if -age > lim.max_future_ns:
            return Reject.FUTURE, (f'stamp {to_s(-age) * 1e3:.1f} ms ahead of the clock '
                                   f'(max_future_stamp {to_s(lim.max_future_ns) * 1e3:g} ms;'
                                   ' are the clocks synchronised?)')
        if age > lim.max_command_age_ns:
            return Reject.STALE, (f'stamp {to_s(age) * 1e3:.1f} ms old (max_command_age '
                                  f'{to_s(lim.max_command_age_ns) * 1e3:g} ms)')
        if self.last_stamp_ns is not None and stamp_ns <= self.last_stamp_ns:
            return Reject.OUT_OF_ORDER, (f'stamp {to_s(self.last_stamp_ns - stamp_ns) * 1e3:.3f}'
                                         ' ms before or at the last accepted one')
        return None

    def _set_state(self, state):
        self.state_changed |= state is not self.state
        self.state = state

    def _zero(self, steady_ns):
        """Zero output at once (no slew limit)."""
        self.output = np.zeros(2)
        self.output_ns = max(self.output_ns, int(steady_ns))
        return Output(self.output.copy())

    def _emit(self, steady_ns, clamped=False):
        """Move the output towards the target under the slew limit; count the limits."""
        steady_ns = max(self.output_ns, int(steady_ns))
        step = self.limits.slew_rate * to_s(steady_ns - self.output_ns)
        delta = self.target - self.output
        within = np.abs(delta) <= step
        limited = not bool(np.all(within))
        self.output = np.where(within, self.target, self.output + np.clip(delta, -step, step))
        self.output_ns = steady_ns
        if clamped:
            self.counts['clamped'] += 1
        if limited:
            self.counts['slew_limited'] += 1
        return Output(self.output.copy(), clamped, limited)
