"""
What a follower does with each input: the decisions of the follower node, ROS-free.

:class:`FollowerSupervisor` is given validated inputs with integer-nanosecond stamps
(``now_ns`` on the node clock, ``steady_ns`` on a steady clock for log throttling)
and answers each with a :class:`Decision`:

* :attr:`Action.CONTROL` -- run the control law at the pose stamp with ``dt``
  (``restart_observer``: re-initialise the observer on the measurement first);
* :attr:`Action.ZERO` -- answer with zero voltages (``reason`` says why);
* :attr:`Action.IGNORE` -- publish nothing (a reference, a lockstep pose waiting for
  its reference, a pose whose stamp repeats or goes backwards: counted in
  :attr:`FollowerSupervisor.dropped`).

It owns the leader references (:class:`~wmr_formation_ros.core.reference.ReferenceBuffer`),
the formation schedule (:class:`~wmr_formation_ros.core.formation_schedule.FormationSchedule`,
runtime changes as :class:`FormationPlan`), the watchdog's deadlines
(:meth:`FollowerSupervisor.watchdog`), the observer-restart policy, the follower's state
(:attr:`FollowerSupervisor.state`, a :class:`~.follower_state.FollowerState`: its authority
``DISARMED``/``ARMED``/``FAULTED`` and its inputs ``WAITING``/``FAILSAFE``/``READY``; the
states and transitions are tabulated in :mod:`.follower_state`; ``armed``, ``ready``,
``failsafe`` and ``faulted`` are read-only views of it) and the
:class:`~wmr_formation_ros.interface.diagnostics.Mode` reported in the diagnostics (the
newest event's).  Log lines are collected in :attr:`FollowerSupervisor.logs`
(:class:`~.log_lines.LogLine`: a :class:`~.log_lines.LogLevel` and the text) for the node
to write.  The parameter-change rules are :mod:`.parameter_changes`.  The rules
(docs/hardware.md, issue #5):

* a pose or reference that cannot be trusted (:mod:`.validation`) is answered with
  zero voltages and a warning once per burst (:class:`~.validation.BurstLog`);
* a pose whose stamp repeats or goes backwards (best-effort transport and mocap
  systems repeat and reorder samples) is dropped without any output: the wheels keep
  the last command until the next pose or the time-out, which counts from the last
  pose that was answered, so a source that only repeats itself still fails safe;
* real time: a pose is controlled with the newest reference extrapolated to its
  stamp, unless that reference is farther than ``reference_timeout`` from the pose
  or none arrived for that long;
* lockstep: a pose is controlled once a reference stamped at or after it arrived
  (re-sent identical poses are ignored; there is no watchdog, the simulator waits);
* the watchdog (real time) fails safe once no pose arrived for ``pose_timeout`` or
  no reference for ``reference_timeout``, keeps the wheels at zero at the control
  rate, and sleeps until the earliest possible time-out (at most
  :data:`WATCHDOG_MAX_NS`) while data flows;
* after a gap (a time-out, no accepted pose for ``pose_timeout``, or a stamp jump
  larger than it) the observer restarts on the current measurement;
* arming (issue #14, :mod:`.arming`): a disarmed follower answers good inputs with
  zero voltages (mode ``disarmed``) and is *ready* once its newest pose and
  reference passed every check; :meth:`FollowerSupervisor.arm` is refused until
  then; after arming the voltage limit ramps up and the reference re-approaches
  from the robot's own output; the same re-approach follows a reference jump, a
  reference stamp gap, a new reference time line and a restart after a time-out;
* a reference that is older than the newest one is accepted as a new time line
  (restarted leader) once no reference was accepted for ``reference_timeout``;
* more than one publisher on ``/leader/reference``
  (:meth:`FollowerSupervisor.reference_publishers`) is a fail-safe until one remains;
* a fault (:meth:`FollowerSupervisor.fault`: an exception in the node, a non-finite
  command) is latched: zero voltages, mode ``fault`` (ERROR), disarmed, until
  :meth:`FollowerSupervisor.arm` clears it;
* resume policy (issue #19): once control has begun, an armed follower whose fail-safe
  lasts at most ``resume_window`` resumes by itself with the voltage ramp and the
  speed-bounded re-approach (after every resume, not only after arming); a longer one
  disarms it (at the moment it exceeds the window), and so does any leader restart (a
  new reference time line, a reference jump beyond ``reference_jump``, or the leader's
  publisher leaving and coming back): it then waits for :meth:`FollowerSupervisor.arm`;
* team stop (:meth:`FollowerSupervisor.team_stop`, ``/team/estop``): disarms, and
  :meth:`FollowerSupervisor.arm` is refused until the stop is released.
"""

from dataclasses import dataclass
from enum import Enum

import numpy as np

from . import follower_state as fs
from . import log_lines
from . import validation as check
from .arming import ArmAnswer, Arming
from .parameter_changes import (apply_formation, changes_formation,  # noqa: F401 - re-exported
                                FORMATION_KEYS, FormationPlan, needs_rebuild, plan_formation,
                                SCHEDULE_KEYS)
from ..core.formation_schedule import FormationSchedule
from ..core.reference import ReferenceBuffer
from ..core.timing import step_seconds, to_ns, to_s
from ..interface.diagnostics import Mode

THROTTLE_S = 5.0              # a continuing burst of rejections is reported again after this
WATCHDOG_MAX_NS = 100_000_000  # longest watchdog sleep while poses and references arrive


class Action(Enum):
    """What the node does with an input."""

    CONTROL = 'control'
    ZERO = 'zero'
    IGNORE = 'ignore'


@dataclass(frozen=True)
class Decision:
    """The answer to one input (see :class:`Action`)."""

    action: Action
    stamp_ns: int = None
    pose: np.ndarray = None          # (3,) measured pose to control with
    reference: object = None         # core.leader.Reference at the pose stamp
    dt: float = 0.0                  # s since the previous controlled pose
    restart_observer: bool = False   # re-initialise the observer on ``pose`` first
    rho: float = None                # formation vector and rates at the stamp
    theta: float = None
    rates: np.ndarray = None         # (4,) rho_dot, theta_dot, rho_ddot, theta_ddot
    reason: str = None               # why zero voltages
    authority: float = 1.0           # fraction of voltage_limit allowed (arming ramp)
    neighbours: np.ndarray = None    # (M, 4) tracked neighbours for the safety filter
    changes: tuple = ()              # scheduled formation changes started at this pose


IGNORE = Decision(Action.IGNORE)


@dataclass(frozen=True)
class SafetyLimits:
    """The follower's time-outs and tolerances, in integer nanoseconds."""

    pose_timeout_ns: int
    reference_timeout_ns: int
    max_future_ns: int
    period_ns: int
    ramp_ns: int = 0                        # voltage ramp after arming
    reference_jump_m: float = float('inf')  # m, a larger reference jump re-approaches
    reapproach_speed: float = float('inf')  # m/s, largest extra speed of a re-approach
    resume_window_ns: int = None            # a longer fail-safe disarms; None: never

    @classmethod
    def from_view(cls, view):
        """Read the time-outs, ``control_period`` (s) and arming limits from a view."""
        inf = float('inf')
        return cls(to_ns(view['pose_timeout']), to_ns(view['reference_timeout']),
                   to_ns(view['max_future_stamp']), to_ns(view['control_period']),
                   to_ns(view.get('arm_ramp_time', 0.0)),
                   float(view.get('reference_jump', inf)),
                   float(view.get('reapproach_speed', inf)),
                   to_ns(view['resume_window']) if 'resume_window' in view else None)


@dataclass(frozen=True)
class WatchdogTick:
    """What one watchdog call decided."""

    publish_zero: bool     # command zero voltages now
    period_ns: int = None  # new watchdog period, None: unchanged
    reason: str = None     # the time-out, None while data flows


class FollowerSupervisor:
    """
    Decisions of one follower controller (see the module documentation).

    Parameters
    ----------
    limits : SafetyLimits
        Time-outs (ns).
    rho, theta : float
        Initial formation vector, m and rad.
    world_frame : str
        ``frame_id`` required on poses and references.
    lockstep : bool
        Wait for a reference at least as new as each pose (simulation).
    now_ns : int
        Node clock at start-up, ns (the time-outs count from it).
    armed : bool
        Armed at start (``arm_on_start``: full authority at once, simulation); else
        disarmed until :meth:`arm`.
    neighbours : wmr_formation_ros.supervision.neighbours.Neighbours, optional
        The safety filter's neighbours (issue #22): control waits until each was
        heard, a near one that is unknown fails safe, lockstep waits for their poses.
    changes : wmr_formation_ros.core.formation_schedule.ScheduledChanges, optional
        Formation changes at given leader times (``formation.changes.*``).

    """

    def __init__(self, limits, rho, theta, world_frame, lockstep, now_ns, armed=True,
                 neighbours=None, changes=None):
        self.limits = limits
        self.neighbours = neighbours if neighbours is not None and len(neighbours) else None
        self.changes = changes if changes is not None and len(changes) else None
        self.initial_formation = (float(rho), float(theta))
        self.leader_offset_ns = None  # pose stamp minus leader time of the newest reference
        self.world_frame = world_frame
        self.lockstep = bool(lockstep)
        self.schedule = FormationSchedule(rho, theta)
        self.references = ReferenceBuffer()
        self.reference_error = None   # why the newest reference was rejected
        self.prev_stamp = None        # stamp of the last controlled pose
        self.pending = None           # lockstep: (stamp_ns, pose) waiting for its reference
        self.state = fs.start(armed)  # authority and inputs (follower_state)
        self.needs_restart = False    # restart the observer at the next controlled pose
        self.started = False          # the controller has run at least one step
        self.last_pose_rx = self.last_accept_rx = self.last_ref_rx = int(now_ns)
        self.dropped = {'repeated': 0, 'out_of_order': 0}   # poses dropped, by kind
        self.forgotten_stamp = None   # last stamp of a time line given up (watchdog)
        self.last_zero_or_control = None   # node time of the last published voltages
        self.pose_log, self.ref_log = check.BurstLog(THROTTLE_S), check.BurstLog(THROTTLE_S)
        self.mode, self.message = Mode.WAITING, 'waiting: no pose yet'
        self.mode_changed = False
        self.watchdog_ns = limits.period_ns // 2
        self.logs = []
        self.arming = Arming(limits.ramp_ns)
        self.publisher_error = None   # more than one publisher on /leader/reference
        self.team_stopped = False     # /team/estop is true: arming is refused
        self.leader_seen = self.leader_gone = False   # reference publisher seen / left
        if not armed:
            self.mode, self.message = Mode.WAITING, 'waiting: no pose yet (disarmed)'

    # -- the state (follower_state) ------------------------------------------
    @property
    def failsafe(self):
        """Reason of the current fail-safe (inputs ``FAILSAFE``), None otherwise."""
        return self.state.failsafe

    @property
    def ready(self):
        """Whether the newest pose and reference passed every check (inputs ``READY``)."""
        return self.state.ready

    @property
    def faulted(self):
        """Reason of the latched fault (authority ``FAULTED``), None otherwise."""
        return self.state.faulted

    # -- reporting -----------------------------------------------------------
    def take_logs(self):
        """Return and forget the collected :class:`~.log_lines.LogLine` values."""
        logs, self.logs = self.logs, []
        return logs

    def take_mode_change(self):
        """Return whether the mode changed since the last call (diagnostics are due)."""
        changed, self.mode_changed = self.mode_changed, False
        return changed

    def _set_mode(self, mode, message):
        self.mode_changed |= mode is not self.mode
        self.mode, self.message = mode, message

    def _enter_failsafe(self, reason, steady_ns, now_ns):
        self.state = fs.reject(self.state, reason, now_ns)
        self._check_resume_window(now_ns)
        if self.pose_log.reject(steady_ns):
            self.logs.append(log_lines.warning(f'fail-safe: {reason}; publishing zero voltages'))
        if self.faulted is None:   # a latched fault stays the reported mode
            self._set_mode(Mode.FAILSAFE, f'failsafe: {reason}')

    def _check_resume_window(self, now_ns):
        """Disarm an armed, started follower whose fail-safe outlasted ``resume_window``."""
        window, state = self.limits.resume_window_ns, self.state
        if window is None or not self.started or not state.armed \
                or state.failsafe is None or state.since_ns is None:
            return
        lasted = now_ns - state.since_ns
        if lasted > window:
            self.disarm(f'fail-safe ({self.failsafe}) lasted {to_s(lasted):.2f} s, longer '
                        f'than resume_window ({to_s(window):g} s)')

    def _zero(self, stamp_ns, reason, now_ns, steady_ns):
        """Answer the pose at ``stamp_ns`` with zero voltages."""
        self._enter_failsafe(reason, steady_ns, now_ns)
        self.last_zero_or_control = now_ns
        return Decision(Action.ZERO, stamp_ns, reason=reason)

    # -- inputs --------------------------------------------------------------
    def on_reference(self, stamp_ns, frame, ref, now_ns, steady_ns, error=None, leader_ns=None):
        """
        Take a leader reference (``error``: it could not be converted).

        ``leader_ns`` is the leader's own time of the reference (its ``time_from_start``;
        the scheduled formation changes run on it).  Returns the decision on a lockstep
        pose that waited for it (else IGNORE).
        """
        if error is None:
            error = check.frame_error(frame, self.world_frame, 'reference') \
                or check.stamp_error(stamp_ns, None, now_ns, self.limits.max_future_ns,
                                     'reference')
        if error is not None:
            self.reference_error = error
            if self.ref_log.reject(steady_ns):
                self.logs.append(log_lines.warning(f'reference rejected: {error}'))
            return self._flush_pending(now_ns, steady_ns)
        stale = self._take_reference(stamp_ns, ref, now_ns)
        if stale is not None:
            if self.ref_log.reject(steady_ns):
                self.logs.append(log_lines.warning(f'reference ignored: {stale}'))
            return IGNORE
        if self.ref_log.accept():
            self.logs.append(log_lines.info('valid leader reference again'))
        self.reference_error = None
        self.last_ref_rx = now_ns
        if leader_ns is not None:
            self.leader_offset_ns = int(stamp_ns) - int(leader_ns)
        if self.lockstep:
            return self._flush_pending(now_ns, steady_ns)
        return IGNORE

    def on_pose(self, stamp_ns, frame, pose, now_ns, steady_ns, error=None):
        """Take a pose (``error``: it could not be converted); return the decision."""
        if error is None:
            error = check.frame_error(frame, self.world_frame, 'pose')
        if error is not None:
            self.last_pose_rx = now_ns
            return self._zero(stamp_ns, error, now_ns, steady_ns)
        if self.lockstep and stamp_ns == self.prev_stamp:
            return IGNORE   # re-sent step, already answered (the answer is reliable)
        last = self.prev_stamp if self.prev_stamp is not None else self.forgotten_stamp
        if last is not None and stamp_ns <= last and (self.prev_stamp is not None
                                                      or stamp_ns == last):
            # repeated or reordered: drop it; not a pose for the time-out either
            self.dropped['repeated' if stamp_ns == last else 'out_of_order'] += 1
            return IGNORE
        self.last_pose_rx = now_ns
        reason = check.stamp_error(stamp_ns, self.prev_stamp, now_ns,
                                   self.limits.max_future_ns) or self.reference_error
        if reason is not None:
            return self._zero(stamp_ns, reason, now_ns, steady_ns)
        if self.lockstep:
            self.pending = (stamp_ns, pose)
            return self._flush_pending(now_ns, steady_ns)
        timeout = self.limits.reference_timeout_ns
        reason = check.reference_error(stamp_ns, self.references.newest_stamp, timeout) \
            or check.timeout_error(now_ns, self.last_ref_rx, timeout, 'reference')
        if reason is not None:
            return self._zero(stamp_ns, reason, now_ns, steady_ns)
        return self._gate(stamp_ns, pose, now_ns, steady_ns)

    def _flush_pending(self, now_ns, steady_ns):
        """Lockstep: decide on the waiting pose once its reference is there (or invalid)."""
        if self.pending is None:
            return IGNORE
        stamp, pose = self.pending
        if self.reference_error is not None:
            self.pending = None
            return self._zero(stamp, self.reference_error, now_ns, steady_ns)
        # every neighbour's pose of the step too (the simulator re-sends every robot's pose
        # while an answer is late: a lost one arrives then, and every step is deterministic)
        neighbours = self.neighbours is None or self.neighbours.ready(stamp)
        if self.references.covers(stamp) and neighbours:
            self.pending = None
            return self._gate(stamp, pose, now_ns, steady_ns)
        return IGNORE

    def neighbour_arrived(self, now_ns, steady_ns):
        """Take note of a neighbour's pose: return the decision on a lockstep pose waiting."""
        return self._flush_pending(now_ns, steady_ns) if self.lockstep else IGNORE

    def _take_reference(self, stamp_ns, ref, now_ns):
        """
        Add a checked reference to the buffer; return why it is ignored, else None.

        A reference not after the newest starts a new time line once none was
        accepted for ``reference_timeout``; a new time line, a stamp gap longer than
        ``reference_timeout`` or a jump beyond ``reference_jump`` from the
        extrapolated previous reference clears the buffer and starts a re-approach.
        """
        newest = self.references.newest_stamp
        timeout = self.limits.reference_timeout_ns
        jump, restarted = None, True
        if newest is not None and stamp_ns <= newest:
            if now_ns - self.last_ref_rx <= timeout:
                return self.references.add(stamp_ns, ref)   # the reason it is ignored
            jump = (f'new leader reference time line (stamp {to_s(stamp_ns - newest):+.3f} s '
                    f'from the previous one after {to_s(now_ns - self.last_ref_rx):.3f} s '
                    'without a reference)')
        elif newest is not None and stamp_ns - newest > timeout:
            # a gap: the leader (or the network) paused; the reference time-out failed
            # safe meanwhile and the resume window decides
            jump, restarted = f'leader reference stamp gap of {to_s(stamp_ns - newest):.3f} s', \
                False
        elif newest is not None:
            moved = float(np.hypot(*(ref.z - self.references.at(stamp_ns).z)))
            if moved > self.limits.reference_jump_m:
                jump = f'leader reference jumped {moved:.3f} m'
        if jump is not None:
            self.references = ReferenceBuffer()
            if restarted and self.changes is not None and self.changes.next:
                # a new leader time line: the scheduled changes start over
                self.changes.reset()
                self.schedule.jump(*self.initial_formation)
            if self.started and restarted and self.state.armed:
                # a restarted (or reset) leader: nobody asked the team to drive again
                self.disarm(f'leader restarted ({jump})')
            elif self.started:   # before the first control there is nothing to jump from
                self.arming.jumped(jump)
                self.logs.append(log_lines.warning(f'{jump}: re-approaching smoothly'))
        return self.references.add(stamp_ns, ref)

    def _gate(self, stamp_ns, pose, now_ns, steady_ns):
        """Act on good inputs: control when armed and healthy, else hold at zero."""
        if self.publisher_error is not None:
            return self._zero(stamp_ns, self.publisher_error, now_ns, steady_ns)
        points = None
        if self.neighbours is not None:
            gate = self.neighbours.check(stamp_ns, pose)
            if gate.failsafe is not None:
                return self._zero(stamp_ns, gate.failsafe, now_ns, steady_ns)
            if gate.waiting is not None:   # not ready: no control, no arming
                self.state = fs.wait(self.state)
                self.last_zero_or_control = now_ns
                self._set_mode(Mode.WAITING, f'waiting: {gate.waiting}')
                return Decision(Action.ZERO, stamp_ns, reason=gate.waiting)
            points = gate.points
        self._check_resume_window(now_ns)   # the fail-safe that ends here may have lasted
        if self.state.armed:
            return self._control(stamp_ns, pose, now_ns, points)   # accepts the inputs
        # disarmed or faulted: zero voltages, the time line advances, the observer
        # restarts when control begins again
        if self.failsafe is not None and self.faulted is None:
            self.logs.append(log_lines.info(f'inputs valid again after fail-safe '
                                            f'({self.failsafe})'))
        self.state = fs.accept(self.state)
        self.pose_log.accept()
        self.prev_stamp = stamp_ns
        self.last_accept_rx = self.last_zero_or_control = now_ns
        self.needs_restart = True
        if self.faulted is None:
            why = f' ({self.state.reason})' if self.state.reason else ''
            ask = 'team stop active' if self.team_stopped else 'call ~/arm'
            self._set_mode(Mode.DISARMED, f'disarmed{why}: ready, {ask}')
        return Decision(Action.ZERO, stamp_ns, reason='disarmed' if self.faulted is None
                        else self.faulted)

    def _control(self, stamp_ns, pose, now_ns, neighbours=None):
        """Control the pose at ``stamp_ns``: reference, formation, time step, restart."""
        ref = self.references.at(stamp_ns)
        started_changes = self._start_due_changes(stamp_ns)
        q, rates = self.schedule.sample(to_s(stamp_ns))
        prev = self.prev_stamp
        gap = prev is not None and stamp_ns - prev > self.limits.pose_timeout_ns
        restart = self.started and (prev is None or self.needs_restart or gap)
        # first pose: the observer starts as configured; after a gap it restarts on the
        # measurement (no peaking, no huge time step)
        dt = step_seconds(stamp_ns, prev) if self.started and not restart else 0.0
        if self.failsafe is not None and self.started:
            # a short fail-safe of a running controller: ramp and re-approach again; before
            # the first control (waiting for the first reference) nothing resumes, and a
            # follower armed at start keeps the paper's transient
            self.arming.resume(f'resume after fail-safe ({self.failsafe})')
        elif restart and self.arming.pending is None:
            self.arming.jumped('restart after a gap')
        ref, started = self.arming.reference(ref, stamp_ns, pose, float(q[0]), float(q[1]),
                                             self.limits.reapproach_speed,
                                             self.limits.period_ns)
        if started is not None:
            self.logs.append(log_lines.info(f're-approach ({started}) over '
                                            f'{to_s(self.arming.reapproach.duration_ns):.2f} s'))
        if self.failsafe is not None:
            self.logs.append(log_lines.info(f'resumed control after fail-safe ({self.failsafe})'
                                            + ('; observer re-initialised' if dt == 0.0 else '')))
        self.started = True
        self.prev_stamp = stamp_ns
        self.last_accept_rx = self.last_zero_or_control = now_ns
        self.pose_log.accept()
        self.state = fs.accept(self.state)
        self.needs_restart = False
        return Decision(Action.CONTROL, stamp_ns, pose, ref, dt, restart, float(q[0]),
                        float(q[1]), rates, authority=self.arming.authority(stamp_ns),
                        neighbours=neighbours, changes=started_changes)

    def leader_time_ns(self, stamp_ns):
        """Return the leader's time at the pose stamp ``stamp_ns`` (None before a reference)."""
        if self.leader_offset_ns is None:
            return None
        return int(stamp_ns) - self.leader_offset_ns

    def _start_due_changes(self, stamp_ns):
        """
        Start the scheduled formation changes whose leader time has come (before sampling).

        Each starts at its own time (converted from leader time to the pose stamps'
        time line), planned as a runtime change; one whose path is unusable is refused
        with an error (the formation stays).  Returns the started change numbers.
        """
        leader = self.leader_time_ns(stamp_ns)
        if self.changes is None or leader is None:
            return ()
        shifted = _ShiftedSchedule(self.schedule, to_s(int(stamp_ns) - leader))
        try:
            started = tuple(self.changes.apply_due(shifted, to_s(leader)))
        except ValueError as exc:
            self.logs.append(log_lines.error(f'scheduled formation change refused: {exc}'))
            return ()
        for k in started:
            self.logs.append(log_lines.info(
                f'formation change {k} (formation.changes, at leader time '
                f'{self.changes.times[k]:g} s) -> rho={self.changes.rho[k]:g} '
                f'theta={self.changes.theta[k]:g} over {self.changes.duration:g} s'))
        return started

    def controlled(self, u_commanded, limit):
        """Report a controlled step's commanded voltages (V); at ``limit``: saturating."""
        if self.faulted is not None:
            return
        if self.arming.ramping:
            self._set_mode(Mode.RUNNING, 'running: voltage ramp')
        elif any(abs(float(u)) >= limit for u in u_commanded):   # scalar: the hot path
            self._set_mode(Mode.SATURATING, 'saturating: a wheel voltage is at the limit')
        else:
            self._set_mode(Mode.RUNNING, 'running')

    # -- arming and faults ---------------------------------------------------
    @property
    def armed(self):
        """Whether the follower may command voltages (authority ``ARMED``)."""
        return self.state.armed

    def arm(self):
        """Arm (``~/arm``): refused with the reason unless ready; clears a fault."""
        if self.armed:
            return ArmAnswer(True, 'already armed')
        if self.team_stopped:
            return ArmAnswer(False, 'not ready to arm: the team stop is active (/team/estop); '
                             'release it first (wmr-formation arm, or /team/release)')
        if not self.ready:
            why = self.failsafe or self.publisher_error or self.message
            return ArmAnswer(False, f'not ready to arm: {why}')
        cleared = self.faulted
        self.state = fs.arm(self.state)
        self.arming.ramp_ns = self.limits.ramp_ns
        self.arming.arm()
        self.needs_restart = True
        ramp = f'voltage ramp over {to_s(self.limits.ramp_ns):g} s'
        cleared_text = f'; fault cleared: {cleared}' if cleared else ''
        self.logs.append(log_lines.info(f'armed ({ramp}{cleared_text})'))
        self._set_mode(Mode.RUNNING, f'running: armed, {ramp}')
        return ArmAnswer(True, f'armed, {ramp}', reset_controller=cleared is not None)

    def disarm(self, reason='~/disarm'):
        """Disarm: zero voltages from the next pose on until armed again."""
        was = self.state.armed
        self.state = fs.disarm(self.state, reason)
        self.arming.disarm()
        self.needs_restart = True
        if was:
            self.logs.append(log_lines.warning(f'disarmed: {reason}; zero voltages until ~/arm'))
        if self.faulted is None:
            self._set_mode(Mode.DISARMED, f'disarmed: {reason}')
        return ArmAnswer(True, 'disarmed' if was else 'already disarmed')

    def team_stop(self, stopped):
        """
        Take the team stop latch (``/team/estop``): true disarms; false releases it.

        Returns whether a stop disarmed an armed follower (zero voltages are due at
        once; a release, also one that arrives while armed, sends nothing: in lockstep a
        spurious zero would be taken as a step's answer).  A release arms nobody: each
        follower waits for :meth:`arm`.
        """
        stopped = bool(stopped)
        was_armed = self.armed
        if stopped and not self.team_stopped:
            self.logs.append(log_lines.warning('team stop (/team/estop)'))
        elif not stopped and self.team_stopped:
            self.logs.append(log_lines.info('team stop released (/team/estop false): call ~/arm'))
        self.team_stopped = stopped
        if stopped:
            self.disarm('team stop (/team/estop)')
        return stopped and was_armed

    def fault(self, reason):
        """Latch a fault: zero voltages, mode ``fault`` (ERROR), disarmed."""
        self.state = fs.fault(self.state, reason)
        self.arming.disarm()
        self.needs_restart = True
        self.logs.append(log_lines.error(f'fault: {reason}; publishing zero voltages, '
                                         'disarmed (call ~/arm to clear)'))
        self._set_mode(Mode.FAULT, f'fault: {reason}')

    def reference_publishers(self, count, steady_ns, now_ns=None):
        """
        Report the number of publishers matched on ``/leader/reference``.

        A leader that left (0 publishers) and came back is a restarted leader: an
        armed, started follower disarms (``now_ns``: node time, for the fail-safe).
        """
        if count == 0 and self.leader_seen:
            self.leader_gone = True
        elif count >= 1:
            self.leader_seen = True
            if self.leader_gone:
                self.leader_gone = False
                if self.started and self.state.armed:
                    self.disarm('leader restarted (its reference publisher left and came '
                                'back)')
        if count > 1:
            error = f'{count} publishers on /leader/reference (one leader expected)'
            if error != self.publisher_error:
                self.publisher_error = error
                self.state = fs.reject(self.state, error, now_ns)
                self.logs.append(log_lines.error(f'{error}: failing safe until one remains'))
                if self.faulted is None:
                    self._set_mode(Mode.FAILSAFE, f'failsafe: {error}')
            return
        if self.publisher_error is not None:
            self.logs.append(log_lines.info(f'one publisher on /leader/reference again '
                                            f'(was: {self.publisher_error})'))
            self.publisher_error = None
            self.references = ReferenceBuffer()   # may hold samples of both leaders
            self.arming.jumped('a second leader left')

    # -- watchdog (real time) ----------------------------------------------
    def watchdog(self, now_ns, steady_ns):
        """Time-outs: fail safe, keep the wheels at zero, choose the next wake-up."""
        lim = self.limits
        reason = check.timeout_error(now_ns, self.last_pose_rx, lim.pose_timeout_ns, 'pose') \
            or check.timeout_error(now_ns, self.last_ref_rx, lim.reference_timeout_ns,
                                   'reference')
        if reason is not None:
            self.needs_restart = True
            self._enter_failsafe(reason, steady_ns, now_ns)
        else:
            self._check_resume_window(now_ns)
        if now_ns - self.last_accept_rx > lim.pose_timeout_ns:
            # no pose accepted for a while: accept a new time line (restarted source),
            # but not the last stamp again (a frozen source that repeats itself)
            if self.prev_stamp is not None:
                self.forgotten_stamp = self.prev_stamp
            self.prev_stamp = None
            self.needs_restart = True
        # no input: keep the wheels at zero at the control rate (rejected inputs are
        # answered one by one)
        zero = reason is not None and (self.last_zero_or_control is None or now_ns
                                       - self.last_zero_or_control >= lim.period_ns * 3 // 4)
        if zero:
            self.last_zero_or_control = now_ns
        period = self._watchdog_period(now_ns, reason is not None)
        changed = period != self.watchdog_ns
        self.watchdog_ns = period
        return WatchdogTick(zero, period if changed else None, reason)

    def _watchdog_period(self, now_ns, failing):
        """Each half period while failing, else until the next deadline (bounded)."""
        lim = self.limits
        fast = lim.period_ns // 2
        if failing:
            return fast
        deadline = min(self.last_pose_rx, self.last_accept_rx) + lim.pose_timeout_ns
        deadline = min(deadline, self.last_ref_rx + lim.reference_timeout_ns)
        return min(max(deadline - now_ns + 1_000_000, fast), WATCHDOG_MAX_NS)

    # -- formation -----------------------------------------------------------
    def plan_formation(self, rho, theta, duration):
        """
        Plan a change to ``(rho, theta)`` over ``duration`` s; ValueError if unusable.

        :func:`~.parameter_changes.plan_formation` from the last controlled pose (a jump
        before the first one).  Changes nothing.
        """
        return plan_formation(self.schedule, self.prev_stamp, rho, theta, duration)

    def apply_formation(self, plan):
        """Install a :class:`~.parameter_changes.FormationPlan` (a jump or a smooth change)."""
        apply_formation(self.schedule, plan)


class _ShiftedSchedule:
    """A :class:`FormationSchedule` seen on the leader's time line (``t + shift`` = stamp s)."""

    def __init__(self, schedule, shift):
        self.schedule, self.shift = schedule, float(shift)

    def plan(self, rho, theta, t, duration):
        """:meth:`FormationSchedule.plan` at leader time ``t``."""
        return self.schedule.plan(rho, theta, t + self.shift, duration)

    def apply(self, coeffs, rho, theta, t, duration):
        """:meth:`FormationSchedule.apply` at leader time ``t``."""
        self.schedule.apply(coeffs, rho, theta, t + self.shift, duration)
