"""
The team guard's decisions, ROS-free: when the whole team must stop (issue #19).

:class:`TeamGuard` is the authority of the team stop ``/team/estop``.  It is given
every robot's pose (stamp, position, orientation quaternion), the arrival of every
follower's command (``wheel_voltages``), the operator heartbeats and periodic ticks,
all with integer-nanosecond times on the node clock (``now_ns``), and keeps the latch:

* a **violation** latches the stop with its reason (:class:`Kind`):

  - ``arena``: a robot outside ``arena.x`` x ``arena.y`` grown by ``guard.arena_margin``
    (negative: shrunk);
  - ``distance``: two robots closer than ``guard.min_distance``;
  - ``jump``: two consecutive poses of a robot farther apart than
    ``guard.max_speed`` * dt + ``guard.jump_tolerance`` (dt from their stamps; a motion
    capture rigid body swapped or re-identified);
  - ``height``: ``|z|`` above ``guard.max_z``; ``tilt``: the angle between the robot's up
    axis and the vertical (at least ``|roll|`` and ``|pitch|``) above ``guard.max_tilt``
    (a flipped or lifted rigid body);
  - ``pose``: no pose of a robot for ``guard.pose_timeout`` (counted from the start
    before the first one): the guard can no longer check where that robot is;
  - ``silent``: a follower that had published no command for ``guard.command_timeout``
    (a healthy follower answers every pose, with zeros when disarmed or failing safe:
    a silent one crashed);
  - ``heartbeat``: no operator heartbeat for ``heartbeat_timeout`` (0 = off);

* :meth:`TeamGuard.stop` latches the stop by request;
* :meth:`TeamGuard.release` clears the latch, refused with the reasons while any
  violation persists, while a robot has no pose yet (its geometry cannot be checked)
  and, with the heartbeat enabled, before the first heartbeat.  A jump is an event: it
  stops the team but does not block a later release;
* a guard starts stopped (``start_stopped``): a restarted guard never releases a stop by
  itself.

Violations that appear while the team is already stopped are logged once when they
appear (and listed in :attr:`TeamGuard.violations`), but the latch keeps its reason.
Log lines are collected in :attr:`TeamGuard.logs` (``(level, text)``) for the node;
:attr:`TeamGuard.revision` changes whenever the state, the reason or the violations
change (the node then publishes ``/team/estop`` and ``/diagnostics``).
"""

from dataclasses import dataclass
from enum import Enum
import itertools
import math

from ..core.timing import NS_PER_S, to_ns

THROTTLE_NS = 5 * NS_PER_S   # a repeating event (jump) of one robot is logged again after this

# Defaults and (low, high) bounds of the guard's parameters (the node's descriptors use them).
DEFAULTS = {
    'guard.arena_margin': 0.1,     # m, tolerance beyond the arena (negative: keep-out band)
    'guard.min_distance': 0.3,     # m, between two robots' positions; 0 = off
    'guard.max_speed': 2.0,        # m/s, fastest plausible robot
    'guard.jump_tolerance': 0.1,   # m, on top of max_speed * dt
    'guard.max_z': 0.5,            # m
    'guard.max_tilt': 0.35,        # rad (20 deg); pi = off
    'guard.pose_timeout': 1.0,     # s
    'guard.command_timeout': 0.5,  # s
    'heartbeat_timeout': 0.0,      # s, 0 = off
}
BOUNDS = {
    'guard.arena_margin': (-1.0, 1.0),
    'guard.min_distance': (0.0, 10.0),
    'guard.max_speed': (0.0, 20.0),
    'guard.jump_tolerance': (0.0, 5.0),
    'guard.max_z': (0.0, 10.0),
    'guard.max_tilt': (0.0, math.pi),
    'guard.pose_timeout': (0.01, 10.0),
    'guard.command_timeout': (0.01, 10.0),
    'heartbeat_timeout': (0.0, 60.0),
}


class Kind(Enum):
    """What stopped the team (the value names it in texts and diagnostics)."""

    ARENA = 'arena'
    DISTANCE = 'distance'
    JUMP = 'jump'
    HEIGHT = 'height'
    TILT = 'tilt'
    POSE = 'pose'
    SILENT = 'silent'
    HEARTBEAT = 'heartbeat'
    REQUEST = 'request'    # /team/stop (not a violation)
    START = 'start'        # started stopped (not a violation)


class State(Enum):
    """The team stop latch (the value is key ``state`` of the diagnostics)."""

    STOPPED = 'stopped'
    RELEASED = 'released'


@dataclass(frozen=True)
class Violation:
    """One violated rule: its :class:`Kind`, the robots concerned and a one-line text."""

    kind: Kind
    robots: tuple
    text: str

    @property
    def key(self):
        """Identity of the condition (the same robots breaking the same rule)."""
        return (self.kind, self.robots)


@dataclass(frozen=True)
class Answer:
    """Answer to a stop or release request (the service response)."""

    success: bool
    message: str


@dataclass(frozen=True)
class GuardLimits:
    """The guard's thresholds: metres, radians, integer nanoseconds."""

    arena: tuple                 # (x_min, x_max, y_min, y_max) allowed, margin included
    min_distance: float
    max_speed: float
    jump_tolerance: float
    max_z: float
    max_tilt: float
    pose_timeout_ns: int
    command_timeout_ns: int
    heartbeat_timeout_ns: int    # 0 = off

    @classmethod
    def from_view(cls, view):
        """
        Check the guard's parameters and build the limits.

        Parameters
        ----------
        view : dict
            ``arena.x``, ``arena.y`` (``[min, max]`` m), the keys of :data:`DEFAULTS`
            (a missing one takes its default).

        Raises
        ------
        ValueError
            Naming the parameter and the rule.

        """
        values = {}
        for name, default in DEFAULTS.items():
            value = view.get(name, default)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f'parameter {name!r} must be a number, got {value!r}') \
                    from None
            low, high = BOUNDS[name]
            if not (low <= value <= high):
                raise ValueError(f'parameter {name!r} must be in [{low:g}, {high:g}], '
                                 f'got {value!r}')
            values[name] = value
        margin = values['guard.arena_margin']
        arena = []
        for name in ('arena.x', 'arena.y'):
            value = view.get(name)
            try:
                lo, hi = (float(v) for v in value)
            except (TypeError, ValueError):
                raise ValueError(f'parameter {name!r} must be [min, max] in metres, got '
                                 f'{value!r}') from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f'parameter {name!r} must be [min, max] with min < max (m), '
                                 f'got {value!r}')
            if lo - margin >= hi + margin:
                raise ValueError(f"parameter 'guard.arena_margin' ({margin:g} m) leaves no "
                                 f'room in {name} {[lo, hi]}')
            arena.extend((lo - margin, hi + margin))
        return cls(tuple(arena), values['guard.min_distance'], values['guard.max_speed'],
                   values['guard.jump_tolerance'], values['guard.max_z'],
                   values['guard.max_tilt'], to_ns(values['guard.pose_timeout']),
                   to_ns(values['guard.command_timeout']), to_ns(values['heartbeat_timeout']))


def check_robots(robots):
    """Return ``robots`` as a tuple; ValueError unless a non-empty list of unique names."""
    if (not isinstance(robots, (list, tuple)) or not robots
            or not all(isinstance(r, str) and r.strip('/') for r in robots)
            or len(set(robots)) != len(robots)):
        raise ValueError("parameter 'robots' must be a non-empty list of unique robot names "
                         f'(namespaces), got {robots!r}')
    return tuple(robots)


def tilt_of(quaternion):
    """
    Angle (rad) between the body's up axis and the world vertical, of ``(x, y, z, w)``.

    ``cos(tilt) = cos(roll) cos(pitch)``: at least ``|roll|`` and ``|pitch|`` whatever the
    Euler convention, ``pi`` for a body upside down.  The quaternion is normalised.
    """
    x, y, z, w = (float(c) for c in quaternion)
    norm2 = x * x + y * y + z * z + w * w
    up_z = 1.0 - 2.0 * (x * x + y * y) / norm2
    return math.acos(min(1.0, max(-1.0, up_z)))


@dataclass(frozen=True)
class Pose:
    """A robot's newest accepted pose: stamp (ns), position (m), tilt (rad), arrival (ns)."""

    stamp_ns: int
    x: float
    y: float
    z: float
    tilt: float
    arrival_ns: int


def _s(ns):
    return ns / NS_PER_S


class TeamGuard:
    """
    The team stop latch and the checks that set it (see the module docstring).

    Parameters
    ----------
    robots : sequence of str
        The team (namespaces), as in the lab file's ``robots``.
    limits : GuardLimits
        The thresholds.
    now_ns : int
        Node clock at start-up (the time-outs of inputs never seen count from it).
    start_stopped : bool
        Start with the latch set (the default of the node).
    pose_topics : dict, optional
        ``{robot: topic}`` named in the texts (remapped names).

    """

    def __init__(self, robots, limits, now_ns, start_stopped=True, pose_topics=None):
        self.robots = check_robots(robots)
        self.limits = limits
        self.start_ns = int(now_ns)
        self.pose_topics = dict(pose_topics or {})
        self.poses = {}          # robot -> Pose
        self.commands = {}       # robot -> arrival (ns) of its newest command
        self.heartbeat_ns = None
        self.dropped = dict.fromkeys(self.robots, 0)  # poses whose stamp did not advance
        self.logs = []
        self.revision = 0
        self.stops = 0           # latches since the start (by violations and requests)
        self.violations = []     # conditions that hold now (:class:`Violation`)
        self._event_logged = {}  # (kind, robot) -> ns of the last log of a repeating event
        if start_stopped:
            self.state, self.cause = State.STOPPED, Kind.START
            self.reason = 'started stopped (start_stopped): call /team/release'
        else:
            self.state, self.cause, self.reason = State.RELEASED, None, ''
        self.evaluate(now_ns)

    # -- state --------------------------------------------------------------
    @property
    def stopped(self):
        """Whether the team stop is latched."""
        return self.state is State.STOPPED

    def take_logs(self):
        """Return the collected ``(level, text)`` log lines and forget them."""
        logs, self.logs = self.logs, []
        return logs

    def _latch(self, violations):
        """Set the latch for ``violations`` (list of :class:`Violation`), log it once."""
        self.state, self.cause = State.STOPPED, violations[0].kind
        self.reason = '; '.join(v.text for v in violations)
        self.stops += 1
        self.revision += 1
        self.logs.append(('error', f'team stop: {self.reason}'))

    # -- inputs -------------------------------------------------------------
    def on_pose(self, robot, stamp_ns, position, quaternion, now_ns):
        """
        Take a validated pose of ``robot`` (finite, unit quaternion, world frame).

        A pose whose stamp does not advance is dropped (counted in :attr:`dropped`),
        unless no pose was accepted for ``guard.pose_timeout`` (a restarted source).
        Returns the violations found (an empty list for a good pose).
        """
        last = self.poses.get(robot)
        restarted = last is not None and \
            now_ns - last.arrival_ns > self.limits.pose_timeout_ns
        if last is not None and stamp_ns <= last.stamp_ns and not restarted:
            self.dropped[robot] += 1
            return []
        x, y, z = (float(v) for v in position)
        pose = Pose(int(stamp_ns), x, y, z, tilt_of(quaternion), int(now_ns))
        self.poses[robot] = pose
        events = []
        if last is not None and not restarted:
            dt = _s(pose.stamp_ns - last.stamp_ns)
            step = math.hypot(x - last.x, y - last.y)
            allowed = self.limits.max_speed * dt + self.limits.jump_tolerance
            if step > allowed:
                events.append(Violation(
                    Kind.JUMP, (robot,),
                    f'pose jump of {robot}: {step:.3f} m in {dt:.3f} s (more than '
                    f'guard.max_speed * dt + guard.jump_tolerance = {allowed:.3f} m; a '
                    'swapped or re-identified rigid body?)'))
        return self.evaluate(now_ns, events)

    def on_command(self, robot, now_ns):
        """Record the arrival of a command of ``robot``'s follower (any content)."""
        self.commands[robot] = int(now_ns)
        return self.evaluate(now_ns)

    def on_heartbeat(self, now_ns):
        """Record an operator heartbeat."""
        self.heartbeat_ns = int(now_ns)
        return self.evaluate(now_ns)

    def tick(self, now_ns):
        """Check the time-outs (the node calls it periodically); returns the violations."""
        return self.evaluate(now_ns)

    # -- requests -----------------------------------------------------------
    def stop(self, reason, now_ns):
        """Latch the stop by request (``reason``: who asked); always succeeds."""
        if self.stopped:
            if self.cause is Kind.START:
                self.cause, self.reason = Kind.REQUEST, reason
                self.revision += 1
            return Answer(True, f'already stopped: {self.reason}')
        self.state, self.cause, self.reason = State.STOPPED, Kind.REQUEST, reason
        self.stops += 1
        self.revision += 1
        self.logs.append(('warning', f'team stop: {reason}'))
        return Answer(True, f'team stopped: {reason}')

    def release(self, now_ns):
        """Clear the latch, or refuse with the reasons why the team may not move."""
        self.evaluate(now_ns)
        blockers = self.blockers(now_ns)
        if blockers:
            text = '; '.join(blockers)
            self.logs.append(('warning', f'release refused: {text}'))
            return Answer(False, f'release refused: {text}')
        if not self.stopped:
            return Answer(True, 'already released')
        was = self.reason
        self.state, self.cause, self.reason = State.RELEASED, None, ''
        self.revision += 1
        self.logs.append(('info', f'team released (was stopped: {was}); nothing moves until '
                                  'the followers are armed and the leader started'))
        return Answer(True, 'team released: arm the followers and start the leader')

    def blockers(self, now_ns):
        """Texts of everything that refuses a release now (violations, missing inputs)."""
        texts = [v.text for v in self.violations]
        for robot in self.robots:
            if robot not in self.poses and not self._held(Kind.POSE, robot):
                texts.append(f'no pose of {robot} yet{self._topic(robot)}: its place cannot '
                             'be checked')
        if self.limits.heartbeat_timeout_ns and self.heartbeat_ns is None \
                and not self._held(Kind.HEARTBEAT, None):
            texts.append('no operator heartbeat yet on /team/heartbeat (heartbeat_timeout '
                         f'{_s(self.limits.heartbeat_timeout_ns):g} s)')
        return texts

    def _held(self, kind, robot):
        return any(v.kind is kind and (robot is None or robot in v.robots)
                   for v in self.violations)

    def _topic(self, robot):
        topic = self.pose_topics.get(robot)
        return f' on {topic}' if topic else ''

    # -- the checks ---------------------------------------------------------
    def conditions(self, now_ns):
        """Return every :class:`Violation` that holds at ``now_ns`` (events excluded)."""
        lim = self.limits
        out = []
        x0, x1, y0, y1 = lim.arena
        for robot in self.robots:
            pose = self.poses.get(robot)
            since = pose.arrival_ns if pose is not None else self.start_ns
            if now_ns - since > lim.pose_timeout_ns:
                what = 'no pose' if pose is None else 'pose lost'
                out.append(Violation(Kind.POSE, (robot,),
                                     f'{what} of {robot}{self._topic(robot)} for '
                                     f'{_s(now_ns - since):.2f} s (guard.pose_timeout '
                                     f'{_s(lim.pose_timeout_ns):g} s)'))
            if pose is None:
                continue
            if not (x0 <= pose.x <= x1 and y0 <= pose.y <= y1):
                out.append(Violation(Kind.ARENA, (robot,),
                                     f'{robot} outside the arena at ({pose.x:.3f}, '
                                     f'{pose.y:.3f}) m (allowed x [{x0:g}, {x1:g}], y '
                                     f'[{y0:g}, {y1:g}] with guard.arena_margin)'))
            if abs(pose.z) > lim.max_z:
                out.append(Violation(Kind.HEIGHT, (robot,),
                                     f'{robot} at z = {pose.z:.3f} m (|z| > guard.max_z '
                                     f'{lim.max_z:g} m: lifted, or a wrong rigid body)'))
            if pose.tilt > lim.max_tilt:
                out.append(Violation(Kind.TILT, (robot,),
                                     f'{robot} tilted by {pose.tilt:.3f} rad (guard.max_tilt '
                                     f'{lim.max_tilt:g} rad: flipped rigid body?)'))
        if lim.min_distance > 0.0:
            for a, b in itertools.combinations(self.robots, 2):
                pa, pb = self.poses.get(a), self.poses.get(b)
                if pa is None or pb is None:
                    continue
                gap = math.hypot(pa.x - pb.x, pa.y - pb.y)
                if gap < lim.min_distance:
                    out.append(Violation(Kind.DISTANCE, (a, b),
                                         f'{a} and {b} are {gap:.3f} m apart (guard.'
                                         f'min_distance {lim.min_distance:g} m)'))
        for robot, last in self.commands.items():
            if now_ns - last > lim.command_timeout_ns:
                out.append(Violation(Kind.SILENT, (robot,),
                                     f'follower {robot} silent: no wheel_voltages for '
                                     f'{_s(now_ns - last):.2f} s (guard.command_timeout '
                                     f'{_s(lim.command_timeout_ns):g} s; crashed?)'))
        if lim.heartbeat_timeout_ns:
            since = self.heartbeat_ns if self.heartbeat_ns is not None else self.start_ns
            if now_ns - since > lim.heartbeat_timeout_ns:
                what = 'no operator heartbeat' if self.heartbeat_ns is None \
                    else 'operator heartbeat lost'
                out.append(Violation(Kind.HEARTBEAT, (),
                                     f'{what} on /team/heartbeat for {_s(now_ns - since):.2f}'
                                     f' s (heartbeat_timeout '
                                     f'{_s(lim.heartbeat_timeout_ns):g} s)'))
        return out

    def evaluate(self, now_ns, events=()):
        """
        Recompute the conditions at ``now_ns`` with ``events`` (jumps); latch if released.

        Returns the conditions and events found.
        """
        found = self.conditions(now_ns)
        before = {v.key for v in self.violations}
        if [v.key for v in found] != [v.key for v in self.violations]:
            self.revision += 1
        self.violations = found
        new = [v for v in found if v.key not in before]
        for event in events:
            key = (event.kind, event.robots)
            last = self._event_logged.get(key)
            if self.stopped and last is not None and now_ns - last < THROTTLE_NS:
                continue
            self._event_logged[key] = now_ns
            new.append(event)
        if not new:
            return found + list(events)
        if self.stopped:
            for violation in new:
                self.logs.append(('warning', f'(team already stopped) {violation.text}'))
        else:
            self._latch(new)
        return found + list(events)

    def describe_violations(self):
        """One line of the conditions that hold (key ``violations`` of the diagnostics)."""
        return '; '.join(v.text for v in self.violations)

    def level(self):
        """``DiagnosticStatus`` level: 2 stopped by a violation, 1 by request, 0 released."""
        if not self.stopped:
            return 0
        return 1 if self.cause in (Kind.REQUEST, Kind.START) else 2
