"""
Follower controller node: pose + leader reference in, wheel voltages out.

One instance per robot, in the robot's namespace (``-r __ns:=/follower_1``).
Subscribes ``pose`` (PoseStamped, sensor-data QoS) and ``/leader/reference``
(MultiDOFJointTrajectory, reliable transient local); publishes ``wheel_voltages``
(Float64MultiArray ``[u_right, u_left]``, reliable) once per accepted or rejected
pose, ``controller_state`` and ``/diagnostics`` (:mod:`wmr_formation_ros.diagnostics`).
The control law is :func:`wmr_formation_ros.core.controllers.build_controller`;
this node only converts messages, holds parameters and calls it.

Fail-safe (docs/hardware.md, issue #5): a pose or reference that cannot be
trusted (:mod:`wmr_formation_ros.ros.validation`) is answered with zero voltages
and a warning once per burst; a watchdog on the node clock at twice the control
rate publishes zero voltages once no pose arrived for ``pose_timeout`` (or no
reference for ``reference_timeout``) and keeps them at zero until data returns.
While data flows the watchdog sleeps until the earliest possible time-out (at
most ``WATCHDOG_MAX_S``) instead of waking at twice the control rate: a node
wake-up costs more CPU than its work on a small machine (BENCHMARKS.md).
After such a gap the observer restarts on the current measurement.  A runtime
change of ``formation.rho``/``formation.theta`` is applied smoothly over
``formation.transition_time`` (:mod:`wmr_formation_ros.core.formation_schedule`).

Lockstep (``lockstep: true``): a pose is processed only once a reference with a
stamp at or after the pose stamp has arrived, so a simulated run is
deterministic (re-sent identical poses are ignored, there is no watchdog: the
simulator waits); otherwise the newest reference is extrapolated to the pose stamp.
"""

from array import array
from collections import deque

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ..core.controllers import build_controller
from ..core.formation_schedule import FormationSchedule
from ..core.timing import step_seconds, to_ns, to_s
from ..diagnostics import (CONTROLLER_STATE_TOPIC, DIAGNOSTICS_TOPIC, level_of, pack_state,
                           status_name, unpack_state)
from ..ros import qos
from ..ros import validation as check
from ..ros.controller_state import reinitialize, transfer_state
from ..ros.conversions import (diagnostic_msg, msg_to_pose, msg_to_reference, time_to_ns,
                               voltages_to_msg)
from ..ros.parameters import BIG, ParameterSet, shipped_specs, Spec
from ..ros.runtime import error_message, FormationNode, main_for

NAME = 'follower_controller'
THROTTLE_S = 5.0   # a continuing burst of rejections is reported again after this long
DIAGNOSTICS_PERIOD_S = 1.0
WATCHDOG_MAX_S = 0.1   # longest watchdog sleep while poses and references arrive
D, B = Parameter.Type.DOUBLE, Parameter.Type.BOOL
FORMATION_KEYS = ('formation.rho', 'formation.theta')


def follower_specs():
    """Parameters of the follower controller node (name -> Spec)."""
    specs = shipped_specs('voltage_limit', 'robot', 'observer', 'rbf', 'controller', 'proposed',
                          'comparison')
    specs.update(shipped_specs('control_period', read_only=True))
    specs['world_frame'] = Spec(
        'frame_id required on poses and references (REP 105 world frame)', read_only=True)
    specs.update({
        'formation.rho': Spec('m, formation distance rho of this follower (> 0)',
                              ptype=D, required=True, bounds=(0.0, BIG)),
        'formation.theta': Spec('rad, formation angle theta of this follower (|theta| < pi/2)',
                                ptype=D, required=True, bounds=(-np.pi / 2, np.pi / 2)),
        'formation.transition_time': Spec(
            's, duration of the smooth (quintic) transition to a new formation vector',
            ptype=D, default=check.TRANSITION_TIME, bounds=(0.0, BIG)),
        'lockstep': Spec('wait for a reference at least as new as each pose (simulation)',
                         ptype=B, default=False, read_only=True),
        'pose_timeout': Spec('s without a pose after which zero voltages are sent',
                             ptype=D, default=check.POSE_TIMEOUT, bounds=(0.0, BIG)),
        'reference_timeout': Spec(
            's: a leader reference older than this (or none for this long) is not used',
            ptype=D, default=check.REFERENCE_TIMEOUT, bounds=(0.0, BIG)),
        'max_future_stamp': Spec('s a stamp may be ahead of the node clock',
                                 ptype=D, default=check.MAX_FUTURE_STAMP, bounds=(0.0, BIG)),
        'quaternion_tolerance': Spec('allowed | |q| - 1 | of an orientation quaternion',
                                     ptype=D, default=check.QUATERNION_TOLERANCE,
                                     bounds=(0.0, 1.0)),
        'hardware_voltage_limit': Spec('V, what the motor drivers accept; voltage_limit <= it',
                                       ptype=D, default=check.HARDWARE_VOLTAGE_LIMIT,
                                       read_only=True),
        'allow_condition_55_violation': Spec(
            'run gains that violate condition (55) with a warning instead of refusing them',
            ptype=B, default=False),
    })
    return specs


def build(view, rho, theta):
    """Validate a follower's parameter view and build its controller at ``(rho, theta)``."""
    warnings = check.check_follower_parameters(view)
    return build_controller(view, [rho], [theta]), warnings


class FollowerController(FormationNode):
    """ROS wrapper of one follower's formation controller."""

    def __init__(self, namespace=None):
        super().__init__(NAME, **({} if namespace is None else {'namespace': namespace}))
        self.params = ParameterSet(self, follower_specs())
        view = self.params.view
        self.world_frame = view['world_frame']
        self.lockstep = bool(view['lockstep'])
        self.robot = self.get_namespace().strip('/') or NAME
        rho, theta = float(view['formation.rho']), float(view['formation.theta'])
        self.controller, warnings = build(view, rho, theta)
        self._warn_55(warnings)
        self.schedule = FormationSchedule(rho, theta)
        self._pending_change = None
        self._read_safety_parameters()
        self.prev_stamp = None        # stamp of the last accepted pose
        self.references = deque(maxlen=64)   # (stamp_ns, Reference), increasing stamps
        self.reference_error = None   # why the newest reference was rejected
        self.pending_pose = None      # lockstep: (stamp_ns, pose) waiting for its reference
        self.failsafe = None          # reason of the current fail-safe, None when running
        self.needs_reinit = False     # restart the observer at the next accepted pose
        self.started = False          # the controller has run at least one step
        self.pose_log, self.ref_log = check.BurstLog(THROTTLE_S), check.BurstLog(THROTTLE_S)
        self.state = ('waiting', 'waiting: no pose yet')
        self.last_values = {}
        now = self._now()
        self.last_pose_rx = self.last_accept_rx = self.last_ref_rx = now
        self.last_pub = None
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.pub = self.create_publisher(Float64MultiArray, 'wheel_voltages', qos.VOLTAGES)
        self.state_pub = self.create_publisher(Float64MultiArray, CONTROLLER_STATE_TOPIC,
                                               qos.VOLTAGES)
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self.create_subscription(MultiDOFJointTrajectory, '/leader/reference',
                                 self._on_reference, qos.REFERENCE_SUB)
        self.create_subscription(PoseStamped, 'pose', self._on_pose, qos.POSE)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self.watchdog = None
        if not self.lockstep:
            self.watchdog = self.create_timer(0.5 * view['control_period'], self._watchdog)
            self.watchdog_ns = self.period_ns // 2
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics, clock=self.steady)
        self.get_logger().info(
            f'{self.controller.name} controller, rho={rho} theta={theta}, '
            f'lockstep={self.lockstep}, pose_timeout={view["pose_timeout"]} s')

    def _read_safety_parameters(self):
        view = self.params.view
        self.pose_timeout_ns = to_ns(view['pose_timeout'])
        self.reference_timeout_ns = to_ns(view['reference_timeout'])
        self.max_future_ns = to_ns(view['max_future_stamp'])
        self.quaternion_tolerance = float(view['quaternion_tolerance'])
        self.period_ns = to_ns(view['control_period'])

    def _now(self):
        return self.get_clock().now().nanoseconds

    def _warn_55(self, problems):
        for problem in problems:
            self.get_logger().warning(f'condition (55) violated (allowed by '
                                      f"'allow_condition_55_violation'): {problem}")

    # -- parameters ---------------------------------------------------------
    def _validate(self, parameters):
        """Reject a change the validation or the core builders refuse, with the reason."""
        names = [p.name for p in parameters]
        view = self.params.candidate(parameters)
        try:
            plan = None
            if any(n in FORMATION_KEYS for n in names):
                plan = self._plan_formation(view)
            new = None
            if any(n not in FORMATION_KEYS + ('formation.transition_time',) for n in names) \
                    or plan is None:
                q = self.controller.rho[0], self.controller.theta[0]
                new, warnings = build(view, *q)
            else:
                warnings = check.check_follower_parameters(view)
            self._pending_change = (names, new, plan, warnings)
        except (ValueError, KeyError, TypeError) as exc:
            self._pending_change = None
            return SetParametersResult(successful=False, reason=error_message(exc))
        return SetParametersResult(successful=True)

    def _plan_formation(self, view):
        """Plan (and validate the path of) a transition to the formation of ``view``."""
        rho, theta = float(view['formation.rho']), float(view['formation.theta'])
        check.check_follower_parameters(view)   # the target itself
        if self.prev_stamp is None:
            return ('jump', rho, theta)
        duration = float(view['formation.transition_time'])
        t = to_s(self.prev_stamp)
        coeffs = self.schedule.plan(rho, theta, t, duration)
        check.check_formation_path(FormationSchedule.path(coeffs, duration))
        return ('move', coeffs, rho, theta, t, duration)

    def _apply(self, parameters):
        """Install the accepted change: new controller (state kept) and/or formation plan."""
        self.params.update(parameters)
        self._read_safety_parameters()
        if self._pending_change is None:
            return
        changed, new, plan, warnings = self._pending_change
        self._pending_change = None
        self._warn_55(warnings)
        if new is not None:
            kept = transfer_state(self.controller, new, changed)
            self.controller = new
            self.get_logger().info(f'parameters {changed} applied '
                                   f'({"state kept" if kept else "controller restarted"})')
        if plan is not None and plan[0] == 'jump':
            self.schedule.jump(plan[1], plan[2])
            self.controller.rho[0], self.controller.theta[0] = plan[1], plan[2]
        elif plan is not None:
            self.schedule.apply(*plan[1:])
            self.get_logger().info(f'formation -> rho={plan[2]} theta={plan[3]} '
                                   f'over {plan[5]} s')

    # -- fail-safe ----------------------------------------------------------
    def _enter_failsafe(self, reason, log):
        """Remember the fail-safe ``reason``; log once per burst (``log`` = BurstLog)."""
        self.failsafe = reason
        if log.reject(self.steady.now().nanoseconds):
            self.get_logger().warning(f'fail-safe: {reason}; publishing zero voltages')
        self._set_state('failsafe', f'failsafe: {reason}')

    def _set_state(self, state, message):
        changed = state != self.state[0]
        self.state = (state, message)
        if changed:
            self._publish_diagnostics()

    def _reject_pose(self, stamp, reason):
        """Reject the current pose: warn (once per burst) and command zero voltages."""
        self._enter_failsafe(reason, self.pose_log)
        self.publish_zero()
        self._publish_state(stamp, None)

    def publish_zero(self):
        """Command the wheels to stop."""
        self.pub.publish(voltages_to_msg(np.zeros(2)))
        self.last_pub = self._now()

    def _watchdog(self):
        """Timer at twice the control rate: time-outs and zero voltages while failing safe."""
        now = self._now()
        reason = check.timeout_error(now, self.last_pose_rx, self.pose_timeout_ns, 'pose')
        if reason is None:
            reason = check.timeout_error(now, self.last_ref_rx, self.reference_timeout_ns,
                                         'reference')
        if reason is not None:
            self.needs_reinit = True
            self._enter_failsafe(reason, self.pose_log)
        if now - self.last_accept_rx > self.pose_timeout_ns:
            # no pose accepted for a while: accept a new time line (restarted source)
            self.prev_stamp = None
            self.needs_reinit = True
        # no input: keep the wheels at zero at the control rate (rejected inputs are
        # answered one by one in the callbacks)
        if reason is not None and (
                self.last_pub is None or now - self.last_pub >= self.period_ns * 3 // 4):
            self.publish_zero()
        self._rearm_watchdog(now, reason is not None)

    def _rearm_watchdog(self, now, failing):
        """Next watchdog call: each half period while failing, else at the next deadline."""
        fast = self.period_ns // 2
        if failing:
            period = fast
        else:
            deadline = min(self.last_pose_rx, self.last_accept_rx) + self.pose_timeout_ns
            deadline = min(deadline, self.last_ref_rx + self.reference_timeout_ns)
            period = min(max(deadline - now + 1_000_000, fast), int(WATCHDOG_MAX_S * 1e9))
        if period != self.watchdog_ns:
            self.watchdog_ns = period
            with self.watchdog.handle:
                self.watchdog.handle.change_timer_period(period)
            self.watchdog.reset()

    # -- inputs -------------------------------------------------------------
    def _on_reference(self, msg):
        now = self._now()
        try:
            stamp, frame, ref = msg_to_reference(msg, self.quaternion_tolerance)
            error = check.frame_error(frame, self.world_frame, 'reference') \
                or check.stamp_error(stamp, None, now, self.max_future_ns, 'reference')
        except ValueError as exc:
            error = str(exc)
        if error is not None:
            self.reference_error = error
            if self.ref_log.reject(self.steady.now().nanoseconds):
                self.get_logger().warning(f'reference rejected: {error}')
            return self._flush_pending()
        if self.references and stamp <= self.references[-1][0]:
            if self.ref_log.reject(self.steady.now().nanoseconds):
                self.get_logger().warning(f'reference ignored: stamp {stamp} ns not after '
                                          f'{self.references[-1][0]} ns')
            return None
        if self.ref_log.accept():
            self.get_logger().info('valid leader reference again')
        self.reference_error = None
        self.last_ref_rx = now
        self.references.append((stamp, ref))
        if self.lockstep:
            self._flush_pending()
        return None

    def _flush_pending(self):
        """Lockstep: process the waiting pose once its reference is there (or invalid)."""
        if self.pending_pose is None:
            return
        stamp, pose = self.pending_pose
        if self.reference_error is not None:
            self.pending_pose = None
            return self._reject_pose(stamp, self.reference_error)
        if self.references and self.references[-1][0] >= stamp:
            self.pending_pose = None
            self._control(stamp, pose)

    def _on_pose(self, msg):
        now = self._now()
        self.last_pose_rx = now
        stamp = time_to_ns(msg.header.stamp)
        try:
            stamp, frame, pose = msg_to_pose(msg, self.quaternion_tolerance)
        except ValueError as exc:
            return self._reject_pose(stamp, str(exc))
        reason = check.frame_error(frame, self.world_frame, 'pose')
        if reason is not None:
            return self._reject_pose(stamp, reason)
        if self.lockstep and stamp == self.prev_stamp:
            return None   # re-sent step, already answered (the answer is reliable)
        reason = check.stamp_error(stamp, self.prev_stamp, now, self.max_future_ns) \
            or self.reference_error
        if reason is not None:
            return self._reject_pose(stamp, reason)
        if self.lockstep:
            self.pending_pose = (stamp, pose)
            return self._flush_pending()
        newest = self.references[-1][0] if self.references else None
        reason = check.reference_error(stamp, newest, self.reference_timeout_ns) \
            or check.timeout_error(now, self.last_ref_rx, self.reference_timeout_ns,
                                   'reference')
        if reason is not None:
            return self._reject_pose(stamp, reason)
        return self._control(stamp, pose)

    def _reference_at(self, stamp):
        """Newest reference not after ``stamp`` (else the oldest), at ``stamp``."""
        chosen = self.references[0]
        for item in self.references:
            if item[0] <= stamp:
                chosen = item
        ref_stamp, ref = chosen
        return ref if ref_stamp == stamp else ref.extrapolate(to_s(stamp))

    def _control(self, stamp, pose):
        ref = self._reference_at(stamp)
        c = self.controller
        q, rates = self.schedule.sample(to_s(stamp))
        c.rho[0], c.theta[0] = q
        c.formation_rates[0] = rates
        gap = self.prev_stamp is not None and stamp - self.prev_stamp > self.pose_timeout_ns
        if not self.started:
            dt = 0.0   # first pose: the observer starts as configured
        elif self.prev_stamp is None or self.needs_reinit or gap:
            reinitialize(c, pose[None, :])   # after a gap: no peaking, no huge time step
            dt = 0.0
        else:
            dt = step_seconds(stamp, self.prev_stamp)
        self.started = True
        out = c.step(pose[None, :], ref.z, ref.z_dot, ref.z_ddot, dt)
        self.prev_stamp = stamp
        self.last_accept_rx = self._now()
        u = check.clamp_voltages(out.u[0], c.voltage_limit)   # defence in depth
        self.pub.publish(voltages_to_msg(u))
        self.last_pub = self._now()
        self._publish_state(stamp, out)
        self.pose_log.accept()
        if self.failsafe is not None:
            self.get_logger().info(f'resumed control after fail-safe ({self.failsafe})'
                                   + ('; observer re-initialised' if dt == 0.0 else ''))
        self.failsafe = None
        self.needs_reinit = False
        saturating = bool(np.any(np.abs(out.u_commanded[0]) >= c.voltage_limit))
        if saturating:
            self._set_state('saturating', 'saturating: a wheel voltage is at the limit')
        else:
            self._set_state('running', 'running')

    def _publish_state(self, stamp, out):
        """Publish the controller state of one answered pose (``out`` None: fail-safe)."""
        if out is None:
            row = pack_state(to_s(stamp), _FailsafeOutput(), failsafe=True)
        else:
            row = pack_state(to_s(stamp), out)
            self.last_values = unpack_state(row)
        if self.state_pub.get_subscription_count():   # skip the work if unread
            self.state_pub.publish(Float64MultiArray(data=array('d', row)))

    def _publish_diagnostics(self):
        state, message = self.state
        values = {} if state in ('failsafe', 'waiting') else self.last_values
        self.diag_pub.publish(diagnostic_msg(
            self._now(), status_name(self.robot), self.robot, level_of(state), message, state,
            values))

    def on_exit(self):
        """Stop the robot: publish zero voltages and wait briefly for delivery."""
        self.publish_zero()
        self.pub.wait_for_all_acked(Duration(seconds=1.0))


class _FailsafeOutput:
    """What :func:`pack_state` reads, for a step answered with zero voltages."""

    nan2 = np.full((1, 2), np.nan)
    e = z_dot_hat = v_hat = w_norm = alpha_m = u_commanded = nan2
    u = np.zeros((1, 2))


def main(args=None):
    """Entry point of ``follower_controller``."""
    main_for(FollowerController, NAME)


if __name__ == '__main__':
    main()
