"""
The plant simulator's decisions, ROS-free (issue #20).

The ``plant_simulator`` node (:mod:`wmr_formation_ros.nodes.plant_simulator`) hands
every wheel-voltage message, every timer tick and what it sees of the graph to the
objects here and only publishes, logs and steps the plant by their answers:

* :class:`CommandHold`: per robot the zero-order hold of the newest valid command,
  clamped to ``voltage_limit``; a command of the wrong length or with a non-finite value
  is rejected and the robot brakes (zero voltage) until the next valid one, the warning
  logged once per burst, then throttled (:class:`.validation.BurstLog`); in real time a
  robot whose valid commands stop for ``command_timeout`` brakes too (node clock, from
  the arrival of its last valid command; the next valid command resumes it).  The
  simulator's input is unstamped: there is no stale-stamp rule here.
* :class:`LockstepStart`: a lockstep run takes step 0 once it was asked to
  (``autostart`` or ``~/start``) and the team is connected (:class:`Connection`); a
  team that does not connect within ``lockstep_give_up`` ends the run.
* :func:`stall_report` and :func:`speed_line`: the one error line of a run that gave up
  (:func:`.lockstep.silence_report` fed from a :class:`Connection`) and the speed line
  at the end of a lockstep run.

Times are integer nanoseconds.
"""

from dataclasses import dataclass
from enum import Enum

import numpy as np

from .lockstep import Evidence, silence_report
from .validation import BurstLog, check_voltage_command, clamp_voltages
from ..core.timing import to_ns, to_s

THROTTLE_S = 1.0   # a continuing burst of rejected commands is logged again after this


class CommandHold:
    """
    The wheel voltages every simulated robot holds (zero-order hold), with its rules.

    Parameters
    ----------
    robots : sequence of str
        Robot names (indexed as the node's topics), for the log lines.
    limit : float
        ``voltage_limit``, V: valid commands are clamped to ``[-limit, limit]``.
    timeout_s : float
        ``command_timeout``, s (> 0): a robot whose last valid command (given with a
        time, real time) is older brakes.
    throttle_s : float
        Within a burst of rejections, a warning at most every ``throttle_s`` s.

    """

    def __init__(self, robots, limit, timeout_s, throttle_s=THROTTLE_S):
        if not timeout_s > 0.0:
            raise ValueError(f"parameter 'command_timeout' must be positive, got {timeout_s}")
        self.robots = list(robots)
        n = len(self.robots)
        self.limit = float(limit)
        self.timeout_s, self.timeout_ns = timeout_s, to_ns(timeout_s)
        self.u = np.zeros((n, 2))          # V, the held voltages (n, 2)
        self.last_ns = [None] * n          # node clock of each robot's last valid command
        self.braking = [False] * n         # braked by the time-out, no valid command since
        self.logs = [BurstLog(throttle_s) for _ in range(n)]
        self.team_log = BurstLog(throttle_s)   # /team/wheel_voltages entries of no robot

    def command(self, i, data, now_ns=None):
        """
        Take robot ``i``'s wheel-voltage command ``data`` (two values, V).

        ``now_ns``: node clock of its arrival (real time: the time-out runs from it);
        None: no time-out (lockstep).  Return None if it was accepted and is held now,
        else the reason it was rejected (the robot brakes: zero voltages).
        """
        reason = check_voltage_command(data)
        if reason is not None:
            self.u[i] = 0.0
            return f'wheel_voltages: {reason}'
        self.u[i] = clamp_voltages(data, self.limit)
        if now_ns is not None:
            self.last_ns[i] = now_ns
        self.braking[i] = False
        self.logs[i].accept()
        return None

    def rejection_warning(self, i, reason, steady_ns):
        """Return the warning to log for robot ``i``'s rejection at ``steady_ns``, or None."""
        if self.logs[i].reject(steady_ns):
            return f'{self.robots[i]}: {reason}; braking (zero voltages)'
        return None

    def team_warning(self, problems, steady_ns):
        """Return the warning to log for unusable ``/team/wheel_voltages`` entries, or None."""
        if self.team_log.reject(steady_ns):
            return f'/team/wheel_voltages: {problems}; those entries ignored'
        return None

    def expire(self, now_ns):
        """
        Brake every robot whose last valid command is older than the time-out at ``now_ns``.

        Return the warnings, one per robot that starts braking now (a braking robot is
        not warned again until a valid command resumes it and times out again).
        """
        warnings = []
        for i, last in enumerate(self.last_ns):
            if last is not None and now_ns - last > self.timeout_ns and not self.braking[i]:
                self.braking[i] = True
                self.u[i] = 0.0
                warnings.append(f'{self.robots[i]}: no voltage command for '
                                f'{to_s(now_ns - last):.3f} s (command_timeout '
                                f'{self.timeout_s} s); braking')
        return warnings


@dataclass(frozen=True)
class Connection:
    """
    What the lockstep simulator sees of its team in the graph.

    ``pose_matched[i]``: robot ``i``'s pose topic has a subscription (its follower's);
    ``command_matched[i]``: its ``wheel_voltages`` topic has a publisher; ``leader``:
    ``/clock`` has a subscription and ``/leader/reference`` a publisher.
    """

    pose_matched: tuple
    command_matched: tuple
    leader: bool

    @property
    def complete(self):
        """Whether every follower and the leader are connected (step 0 may be taken)."""
        return self.leader and all(self.pose_matched) and all(self.command_matched)

    def unconnected(self):
        """Return the indices of the robots not connected (all of them without the leader)."""
        return [i for i, (pose, command) in enumerate(zip(self.pose_matched,
                                                          self.command_matched))
                if not (self.leader and pose and command)]

    def evidence(self, robots, diagnostics):
        """One :class:`.lockstep.Evidence` per robot; ``diagnostics``: robot -> key values."""
        return [Evidence(pose, command, diagnostics.get(robot)) for robot, pose, command
                in zip(robots, self.pose_matched, self.command_matched)]


class Start(Enum):
    """What a lockstep simulator does on a watch tick before step 0."""

    WAIT = 'wait'              # not asked to start (autostart false, no ~/start yet)
    GO = 'go'                  # asked and connected: take step 0
    CONNECTING = 'connecting'  # asked, the team not connected yet
    GIVE_UP = 'give_up'        # asked, and the team did not connect within give_up_ns


class LockstepStart:
    """
    When a lockstep run takes step 0.

    Parameters
    ----------
    stepper : LockstepStepper
        The run's stepper (its :meth:`~.lockstep.LockstepStepper.connecting` times the
        connection against ``lockstep_give_up``).
    autostart : bool
        Start once connected without a call of ``~/start``.

    """

    def __init__(self, stepper, autostart):
        self.stepper = stepper
        self.started = False
        self.requested = bool(autostart)

    def request(self):
        """``~/start`` was called (idempotent); return the service's answer message."""
        self.requested = True
        return 'already running' if self.started else 'starting when connected'

    def check(self, now_ns, connection):
        """
        Return the :class:`Start` decision at steady ``now_ns``.

        ``connection``: a callable returning the :class:`Connection` (asked only once a
        start was requested).
        """
        if self.started or not self.requested:
            return Start.WAIT
        if connection().complete:
            self.started = True
            return Start.GO
        return Start.GIVE_UP if self.stepper.connecting(now_ns) else Start.CONNECTING


def stall_report(robots, silent, connection, diagnostics, stepper, starting=False):
    """
    Return the one error line of a lockstep run that gives up.

    Parameters
    ----------
    robots : sequence of str
        Every robot's name.
    silent : sequence of int
        Indices of the silent robots.
    connection : Connection
        The graph as the simulator sees it now.
    diagnostics : dict
        Robot name -> key values of its last ``/diagnostics`` status (absent: none).
    stepper : LockstepStepper
        The run's stepper (step, stamp, ``give_up_ns``).
    starting : bool
        The team never connected (no step was taken).

    Returns
    -------
    str
        :func:`.lockstep.silence_report`'s ``lockstep stalled ...`` line.

    """
    return silence_report(robots, silent, connection.evidence(robots, diagnostics),
                          stepper.k, stepper.stamp_ns, stepper.give_up_ns, connection.leader,
                          starting)


def speed_line(steps, period_ns, wall_s):
    """
    Return the lockstep speed line: ``steps`` taken in ``wall_s`` s of wall time.

    None if no step was taken or the run never started (``wall_s`` None).
    """
    if wall_s is None or not steps:
        return None
    sim = steps * period_ns * 1e-9
    return (f'lockstep speed: {steps} steps ({sim:.2f} s simulated) in {wall_s:.3f} s wall, '
            f'{wall_s / steps * 1e3:.3f} ms per step, {sim / wall_s:.2f} x real time')
