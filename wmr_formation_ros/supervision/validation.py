"""
Input and parameter validation of the nodes, as pure functions (no ROS import).

What a follower must not trust (issue #5, docs/hardware.md): every check returns
``None`` for good data or a short reason, which the node logs (once per burst,
:class:`BurstLog`) and answers with zero voltages.  Parameter checks raise
``ValueError`` naming the parameter and the rule, which the node turns into a
refused start-up (exit status 2) or a refused ``set_parameters``.
"""

import math

import numpy as np

from ..core.controllers import CONTROLLERS, ProposedGains
from ..core.formation import validate_formation
from ..core.timing import NS_PER_S

# Defaults of the safety parameters of the follower (seconds unless noted).
POSE_TIMEOUT = 0.5             # like diff_drive_controller's cmd_vel_timeout
REFERENCE_TIMEOUT = 0.5
MAX_FUTURE_STAMP = 0.25        # a stamp this far ahead of the node clock is rejected
QUATERNION_TOLERANCE = 0.01    # | ||q|| - 1 | allowed
HARDWARE_VOLTAGE_LIMIT = 24.0  # V
TRANSITION_TIME = 3.0          # s, duration of a runtime formation change
ARM_RAMP_TIME = 2.0            # s, voltage ramp from 0 to voltage_limit after ~/arm
REFERENCE_JUMP = 0.05          # m, a larger reference jump starts a re-approach
REAPPROACH_SPEED = 0.5         # m/s, largest extra speed a re-approach asks for
RESUME_WINDOW = 1.0            # s, a longer fail-safe disarms (issue #19)

# Upper bounds of the safety parameters (descriptor ranges and the checks below):
# a watchdog of hours is no watchdog, and 1e300 s overflows the nanosecond clock.
UPPER = {
    'pose_timeout': 2.0,              # s
    'reference_timeout': 2.0,         # s
    'max_future_stamp': 1.0,          # s
    'arm_ramp_time': 30.0,            # s
    'reference_jump': 10.0,           # m
    'reapproach_speed': 5.0,          # m/s
    'resume_window': 10.0,            # s
    'formation.transition_time': 60.0,  # s
    'voltage_limit': 48.0,            # V
    'hardware_voltage_limit': 48.0,   # V
}
# What a follower refuses to change while armed (disarm first); voltage_limit may
# only be lowered while armed.
LOCKED_WHILE_ARMED = ('pose_timeout', 'reference_timeout', 'max_future_stamp',
                      'quaternion_tolerance', 'arm_ramp_time', 'reference_jump',
                      'reapproach_speed', 'resume_window')
# Parameters of the control law itself: refused while armed unless the follower was started
# with allow_live_gain_changes (issue #19; a gain change moves the closed loop's equilibrium
# and the proof of Theorem 1 assumes constant gains)
GAIN_PREFIXES = ('robot.', 'observer.', 'rbf.', 'proposed.', 'comparison.')
GAIN_NAMES = ('controller',)
COMMAND_TIMEOUT = 0.2          # s, plant simulator: brake after this long without commands
POSITION_LIMIT = 1.0e6         # m, a finite but absurd position is not a measurement


def yaw_of(q, tolerance, what):
    """
    Return the yaw of quaternion ``q = (x, y, z, w)``.

    Raises ``ValueError`` for non-finite components (mocap sends a NaN quaternion
    for a lost body) and for a norm farther than ``tolerance`` from 1.  Scalar
    arithmetic (a pose per control period: no numpy call overhead); the yaw is
    :func:`~.geometry.quaternion_to_yaw`'s, bit for bit.
    """
    x, y, z, w = (float(c) for c in q)
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z) and math.isfinite(w)):
        raise ValueError(f'{what}: non-finite orientation')
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not abs(norm - 1.0) <= tolerance:
        raise ValueError(f'{what}: orientation is not a unit quaternion '
                         f'(norm {norm:.6g}, tolerance {tolerance:g})')
    # numpy's arctan2 (not math.atan2, which differs by an ulp in ~9 % of angles)
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def position_of(values, what, limit=POSITION_LIMIT):
    """Return ``values`` as a float array; ValueError if non-finite or beyond ``limit`` m."""
    values = [float(v) for v in values]
    for v in values:
        if not abs(v) <= limit:   # NaN fails this too
            if not all(math.isfinite(u) for u in values):
                raise ValueError(f'{what}: non-finite value {values}')
            raise ValueError(f'{what}: implausible value {values} (beyond {limit:g} m)')
    return np.array(values)


def frame_error(frame, expected, what):
    """Reason if ``frame`` is not ``expected`` (``world_frame``), with the remedy; else None."""
    if frame != expected:
        return (f'{what} frame {frame!r} is not {expected!r} (world_frame): publish it in '
                f"{expected!r}, or, if {frame!r} is your world frame (a mocap's frame_id), "
                f'set world_frame:={frame} on every node')
    return None


def stamp_error(stamp_ns, prev_ns, now_ns, max_future_ns, what='pose'):
    """
    Reason why a stamp cannot be trusted, else None.

    A stamp must be strictly after the previous accepted one (``prev_ns``, None at
    the start) and not more than ``max_future_ns`` ahead of the node clock
    ``now_ns`` (skipped while the clock reads 0: simulated time not started yet).
    """
    if prev_ns is not None and stamp_ns <= prev_ns:
        kind = 'repeats' if stamp_ns == prev_ns else 'goes backwards from'
        return f'{what} stamp {stamp_ns} ns {kind} {prev_ns} ns'
    if now_ns > 0 and stamp_ns - now_ns > max_future_ns:
        return (f'{what} stamp {(stamp_ns - now_ns) / NS_PER_S:.3f} s in the future '
                f'of the node clock')
    return None


def reference_error(pose_stamp_ns, ref_stamp_ns, timeout_ns):
    """Reason if no reference exists or it is older (or newer) than ``timeout_ns``."""
    if ref_stamp_ns is None:
        return 'no leader reference received'
    age = pose_stamp_ns - ref_stamp_ns
    if abs(age) > timeout_ns:
        return (f'leader reference stale ({age / NS_PER_S:.3f} s from the pose, '
                f'reference_timeout {timeout_ns / NS_PER_S:g} s)')
    return None


def timeout_error(now_ns, last_ns, timeout_ns, what):
    """Reason if nothing arrived for longer than ``timeout_ns`` (``last_ns`` = last arrival)."""
    if now_ns - last_ns > timeout_ns:
        return f'{what} timeout ({(now_ns - last_ns) / NS_PER_S:.3f} s without {what})'
    return None


class BurstLog:
    """
    Decide when a rejection is logged: once when a burst starts, then throttled.

    A burst is a run of rejections between two accepted inputs.  Within a burst a
    new reason is logged at most every ``throttle_s`` seconds.
    """

    def __init__(self, throttle_s=1.0):
        self.throttle_ns = int(throttle_s * NS_PER_S)
        self.in_burst = False
        self.last_ns = None
        self.count = 0

    def reject(self, now_ns):
        """Record a rejection at ``now_ns``; return True if it should be logged."""
        self.count += 1
        if not self.in_burst:
            self.in_burst = True
            self.last_ns = now_ns
            return True
        if now_ns - self.last_ns >= self.throttle_ns:
            self.last_ns = now_ns
            return True
        return False

    def accept(self):
        """Record an accepted input; return the number of rejections of the ended burst."""
        ended = self.count if self.in_burst else 0
        self.in_burst = False
        self.count = 0
        return ended


def _positive(view, name, allow_zero=False):
    value = view.get(name)
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'parameter {name!r} must be a number, got {value!r}') from None
    ok = value >= 0.0 if allow_zero else value > 0.0
    if not (math.isfinite(value) and ok):
        rule = 'non-negative' if allow_zero else 'positive'
        raise ValueError(f'parameter {name!r} must be finite and {rule}, got {value}')
    return value


def check_safety_parameters(view):
    """Validate the follower's safety parameters; raise ValueError naming the rule."""
    for name in ('pose_timeout', 'reference_timeout', 'formation.transition_time',
                 'control_period', 'hardware_voltage_limit'):
        _positive(view, name)
    _positive(view, 'max_future_stamp', allow_zero=True)
    for name, zero in (('arm_ramp_time', True), ('reference_jump', False),
                       ('reapproach_speed', False)):
        if name in view:
            _positive(view, name, allow_zero=zero)
    for name, upper in UPPER.items():
        if name in view and float(view[name]) > upper:
            raise ValueError(f'parameter {name!r} must be at most {upper:g}, '
                             f'got {float(view[name]):g}')
    tol = _positive(view, 'quaternion_tolerance')
    if not tol < 1.0:
        raise ValueError(f"parameter 'quaternion_tolerance' must be below 1, got {tol}")
    limit = _positive(view, 'voltage_limit')
    hardware = float(view['hardware_voltage_limit'])
    if limit > hardware:
        raise ValueError(f"parameter 'voltage_limit' ({limit:g} V) must not exceed "
                         f"'hardware_voltage_limit' ({hardware:g} V)")


def check_condition_55(view):
    """
    Check condition (55) of the paper for the proposed law.

    Returns the list of violated parts when ``allow_condition_55_violation`` is
    true (the node warns), raises ValueError when it is false, and returns an
    empty list when the condition holds or the comparison law is used.
    """
    if str(view.get('controller')) != 'proposed':
        return []
    problems = ProposedGains.from_params(view).condition_55()
    if problems and not bool(view.get('allow_condition_55_violation', False)):
        raise ValueError('gains violate condition (55) of the paper: ' + '; '.join(problems)
                         + " (set 'allow_condition_55_violation: true' to run anyway, "
                         'see docs/paper_notes.md item 2)')
    return problems


def check_follower_parameters(view):
    """
    Validate a follower's parameter view before building its controller.

    Raises ``ValueError`` naming the parameter and the rule; returns warnings
    (violated parts of condition (55) when explicitly allowed).
    """
    controller = str(view.get('controller'))
    if controller not in CONTROLLERS:
        raise ValueError(f"parameter 'controller' must be one of {CONTROLLERS}, "
                         f'not {controller!r}')
    check_safety_parameters(view)
    validate_formation(view['formation.rho'], view['formation.theta'])
    return check_condition_55(view)


def check_formation_path(samples):
    """Validate every ``(rho, theta)`` of a planned formation transition (ValueError)."""
    samples = np.asarray(samples, dtype=float).reshape(-1, 2)
    try:
        validate_formation(samples[:, 0], samples[:, 1])
    except ValueError as exc:
        raise ValueError(f'formation transition passes an unusable formation: {exc}') \
            from None


def check_voltage_command(data, n_expected=2):
    """Reason why a wheel voltage command is unusable, else None."""
    if len(data) != n_expected:
        return f'expected {n_expected} values, got {len(data)}'
    values = [float(v) for v in data]
    if not all(math.isfinite(v) for v in values):
        return f'non-finite value {values}'
    return None


def clamp_voltages(u, limit):
    """
    Clamp voltages to ``[-limit, limit]``; non-finite entries become 0.

    ``u``: the voltages of one robot (a sequence); scalar arithmetic, one call per command.
    """
    limit = float(limit)
    return np.array([min(max(x, -limit), limit) if math.isfinite(x) else 0.0
                     for x in (float(v) for v in u)])


def _same(a, b):
    """Whether two parameter values are equal (scalars, strings or arrays)."""
    if np.shape(a) != np.shape(b):
        return False
    return bool(np.all(np.asarray(a) == np.asarray(b)))


def is_gain(name):
    """Whether parameter ``name`` belongs to the control law (``controller`` and gains)."""
    return name in GAIN_NAMES or name.startswith(GAIN_PREFIXES)


def armed_change_error(current, changes, allow_gains=False):
    """
    Reason why ``changes`` (name -> new value) are refused while armed, else None.

    ``current`` is the view in force.  The time-outs, tolerances and arming limits
    of :data:`LOCKED_WHILE_ARMED` are fixed while armed; ``voltage_limit`` may only
    be lowered; ``controller`` and the gains and model (:func:`is_gain`) only change
    while armed when ``allow_gains`` (``allow_live_gain_changes``).  The formation
    vector may change (its transition is smooth and checked).
    """
    for name, value in changes.items():
        if is_gain(name) and not allow_gains and not _same(value, current.get(name)):
            return (f'parameter {name!r} cannot change while armed (call ~/disarm first, '
                    'or start the follower with allow_live_gain_changes:=true)')
        if name in LOCKED_WHILE_ARMED and not _same(value, current.get(name)):
            return (f'parameter {name!r} cannot change while armed '
                    '(call ~/disarm first)')
        if name == 'voltage_limit' and float(value) > float(current[name]):
            return (f"parameter 'voltage_limit' may only be lowered while armed "
                    f'({float(current[name]):g} V -> {float(value):g} V; call ~/disarm first)')
    return None
