"""
Follower controller node: pose + leader reference in, wheel voltages out.

One instance per robot, in the robot's namespace (``-r __ns:=/follower_1``).
Subscribes ``pose`` (``pose_type``: PoseStamped by default, or the pose of an Odometry or a
PoseWithCovarianceStamped) and ``/leader/reference`` (MultiDOFJointTrajectory),
requesting best effort + volatile so that every publisher matches (lockstep: a
reliable, transient-local reference; refused publishers are reported on
``/diagnostics``, :func:`..interface.contract.requested`); publishes ``wheel_voltages``
(Float64MultiArray ``[u_right, u_left]``, reliable) once per accepted or rejected
pose, ``controller_state`` and ``/diagnostics`` (:mod:`wmr_formation_ros.interface.diagnostics`);
the contract is :mod:`wmr_formation_ros.interface.contract`.  In a ``follower_team`` with
the team transport (``team=``, simulation) the team's node delivers the pose and reference
(:meth:`FollowerController.take_pose`, ...) and publishes the commands on
``/team/wheel_voltages`` instead (:mod:`wmr_formation_ros.nodes.follower_team`).

The node converts messages, holds parameters, publishes and logs.  What to do with
each input -- control with which time step, restart the observer, answer with zero
voltages, ignore -- is decided by :class:`~..supervision.supervisor.FollowerSupervisor`
(ROS-free, unit-tested): the fail-safe rules of docs/hardware.md, the watchdog
(real time; it sleeps until the earliest possible time-out while data flows,
because a wake-up costs more CPU than its work on a small machine, BENCHMARKS.md),
the lockstep rule (a pose is processed once a reference stamped at or after it
arrived) and the smooth runtime change of ``formation.rho``/``formation.theta``
over ``formation.transition_time``.  The control law is
:func:`wmr_formation_ros.core.controllers.build_controller`.

Arming (issue #14): unless ``arm_on_start`` (simulation), the follower starts
disarmed and answers every pose with zero voltages until the ``std_srvs/Trigger``
service ``~/arm`` succeeds (refused until the inputs are good); ``~/disarm`` stops it
again.  Faults: an exception in any callback, timer, service or parameter change,
and a non-finite command, publish zero voltages, report ERROR (state ``fault``) on
``/diagnostics`` and disarm; the node keeps running and keeps answering with zeros
until ``~/arm`` clears the fault (the controller then starts afresh).  An exception
that escapes anyway ends the process after zero voltages (:func:`..ros.runtime.run`).
"""

from array import array
import math
import traceback

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ..core import kernel as K
from ..core.formation_schedule import ScheduledChanges
from ..core.safety import SafetyFilter, SafetyOptions, STATUS_NAMES
from ..core.timing import to_ns, to_s
from ..interface import contract
from ..interface.diagnostics import (failsafe_state, INDEX, neighbour_pairs, pack_state,
                                     SafetyReport, status_name, unpack_state, WARN,
                                     write_state_record)
from ..ros import qos
from ..ros.conversions import (diagnostic_msg, msg_to_pose, msg_to_reference, pose_message,
                               reference_leader_ns, time_to_ns, voltages_to_joint_state,
                               voltages_to_msg)
from ..ros.graph_report import QoSReports
from ..ros.parameters import ParameterSet
from ..ros.runtime import error_message, FormationNode, main_for, write_logs
from ..ros.specs import follower_specs, MAX_POSE_AGE  # noqa: F401 - MAX_POSE_AGE: re-exported
from ..supervision import validation as check
from ..supervision.command_guard import check_joint_names
from ..supervision.controller_state import reinitialize
from ..supervision.neighbours import Neighbours
from ..supervision.parameter_changes import (apply_change, armed_refusal, build,
                                             condition_55_lines, plan_change)
from ..supervision.pose_age import PoseAges
from ..supervision.supervisor import Action, FollowerSupervisor, SafetyLimits
from ..supervision.team_transport import command_names

NAME = 'follower_controller'
DIAGNOSTICS_PERIOD_S = 1.0
D, B, S = Parameter.Type.DOUBLE, Parameter.Type.BOOL, Parameter.Type.STRING


class FollowerController(FormationNode):
    """ROS wrapper of one follower's formation controller."""

    def __init__(self, namespace=None, remaps=(), team=None):
        self.team = team   # a follower_team's TeamTransport (None: this node's own topics)
        kwargs = {} if namespace is None else {'namespace': namespace}
        if remaps:   # this node only (a follower_team hosts several)
            kwargs['cli_args'] = ['--ros-args'] + [
                a for source, target in remaps for a in ('-r', f'{source}:={target}')]
        super().__init__(NAME, **kwargs)
        self.params = ParameterSet(self, follower_specs())
        view = self.params.view
        self.robot = self.get_namespace().strip('/') or NAME
        rho, theta = float(view['formation.rho']), float(view['formation.theta'])
        self._build_decisions(view, rho, theta)
        self._create_publishers(view)
        self._create_subscriptions(view)
        self._create_services_and_timers(view)
        self.get_logger().info(
            f'{self.controller.name} controller, rho={rho} theta={theta}, '
            f'lockstep={self.sup.lockstep}, pose_timeout={view["pose_timeout"]} s, '
            + ('armed at start' if view['arm_on_start'] else 'disarmed (call ~/arm)')
            + (f', safety filter on (neighbours: '
               f'{", ".join(self.neighbours.names) if self.neighbours else "none"})'
               if self.safety.enabled else ''))

    def _build_decisions(self, view, rho, theta):
        """Build the ROS-free objects: the control law, the supervisor, the neighbours."""
        self.controller, warnings = build(view, rho, theta)
        write_logs(self.get_logger(), condition_55_lines(warnings))
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.safety = SafetyOptions.from_params(view)
        self.neighbours = self._neighbours(view)
        self.safety_filter = None   # (gain table, SafetyFilter) of the current controller
        self.safety_report = SafetyReport()
        self.sup = FollowerSupervisor(SafetyLimits.from_view(view), rho, theta,
                                      view['world_frame'], view['lockstep'], self._now(),
                                      armed=view['arm_on_start'], neighbours=self.neighbours,
                                      changes=ScheduledChanges.from_params(view))
        self.quaternion_tolerance = float(view['quaternion_tolerance'])
        self.ages = PoseAges()
        self.age_warned = False
        self._pending_change = None
        self.last_row = None   # controller_state row of the last controlled step
        self.state_record = view['state_record_dir'] or None
        self.state_rows = []   # every controller_state row, when state_record_dir is set

    def _create_publishers(self, view):
        """Create ``wheel_voltages`` (+ stamped), ``controller_state``, ``/diagnostics``."""
        check_joint_names(view['joint_names'])
        self.joint_names = list(view['joint_names'])
        self.pub = None   # with the team transport: the team's /team/wheel_voltages
        if self.team is None:
            self.pub = self.create_publisher(Float64MultiArray, contract.WHEEL_VOLTAGES.name,
                                             qos.VOLTAGES)
        else:
            self.command_names = command_names(self.robot, self.joint_names)
        self.voltage_msg = Float64MultiArray()   # refilled per command (no construction)
        self.stamped_pub = self.create_publisher(   # the same voltages, stamped (issue #19)
            JointState, contract.WHEEL_VOLTAGES_STAMPED.name,
            qos.of(contract.WHEEL_VOLTAGES_STAMPED))
        self.state_pub = self.create_publisher(Float64MultiArray, contract.CONTROLLER_STATE.name,
                                               qos.CONTROLLER_STATE)
        self.diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS.name,
                                              qos.DIAGNOSTICS)

    def _create_subscriptions(self, view):
        """Subscribe the reference, the poses (own, neighbours') and the team stop latch."""
        guard = self._guarded
        self.qos_reports = QoSReports(self, f'{status_name(self.robot)}: QoS', self.robot,
                                      self._publish_diagnostics)
        lockstep = self.sup.lockstep
        pose_class, self.to_pose_stamped = pose_message(view['pose_type'])
        self.ref_sub = None
        # the team transport delivers the reference and the poses (own, neighbours')
        self.team_inputs = (guard(self._on_reference, 'the reference callback'),
                            guard(self.take_pose, 'the pose callback'),
                            guard(self.take_neighbour_pose, 'a neighbour pose callback'))
        if self.team is not None:
            self.team.register(self)
        else:
            self._subscribe_own_inputs(pose_class, lockstep)
        self.create_subscription(   # the team stop latch (issue #19)
            Bool, contract.TEAM_ESTOP.name, guard(self._on_team_stop, 'the team stop callback'),
            **self.qos_reports.subscription_kwargs(contract.requested(contract.TEAM_ESTOP)))

    def _subscribe_own_inputs(self, pose_class, lockstep):
        """Subscribe ``/leader/reference``, ``pose`` and the neighbours' poses."""
        guard = self._guarded
        self.ref_sub = self.create_subscription(
            MultiDOFJointTrajectory, contract.REFERENCE.name,
            guard(self._on_reference, 'the reference callback'),
            **self.qos_reports.subscription_kwargs(contract.requested(contract.REFERENCE,
                                                                      lockstep)))
        self.create_subscription(
            pose_class, contract.POSE.name, guard(self._on_pose, 'the pose callback'),
            **self.qos_reports.subscription_kwargs(contract.requested(contract.POSE, lockstep)))
        for name in (self.neighbours.names if self.neighbours is not None else ()):
            # the neighbour's contract pose, as its own follower hears it (a remap of
            # /<neighbour>/pose on this node follows a moved topic, interface.remaps)
            topic = contract.POSE.of(name)
            self.create_subscription(
                pose_class, topic, guard(self._neighbour_callback(name),
                                         f'the pose callback of neighbour {name}'),
                **self.qos_reports.subscription_kwargs(
                    contract.requested(contract.POSE, lockstep), topic))

    def _reference_publishers(self):
        """Return the number of ``/leader/reference`` publishers this follower hears."""
        sub = self.ref_sub if self.team is None else self.team.ref_sub
        return sub.get_publisher_count() if sub is not None else 0

    def _create_services_and_timers(self, view):
        """Add the parameter callbacks, ``~/arm``/``~/disarm``, watchdog and diagnostics."""
        guard = self._guarded
        self.add_on_set_parameters_callback(guard(
            self._validate, 'the parameter check',
            lambda exc: SetParametersResult(successful=False, reason=f'internal error: {exc}')))
        self.add_post_set_parameters_callback(guard(self._apply, 'a parameter change'))
        for service, callback in (('~/arm', self._arm), ('~/disarm', self._disarm)):
            self.create_service(Trigger, service, guard(callback, service))
        self.watchdog = None
        if not self.sup.lockstep:
            self.watchdog = self.create_timer(0.5 * view['control_period'],
                                              guard(self._watchdog, 'the watchdog'))
        self.create_timer(DIAGNOSTICS_PERIOD_S, guard(self._on_diagnostics_timer,
                                                      'the diagnostics timer'),
                          clock=self.steady)

    def _neighbours(self, view):
        """Return the filter's :class:`Neighbours` (None without the filter or neighbours)."""
        names = [str(n).strip('/') for n in view['safety.neighbours']]
        if not self.safety.enabled:
            return None
        if not self.controller.compiled:
            raise ValueError("parameter 'safety.enabled' needs the compiled kernel (numba)")
        if len(set(names)) != len(names) or not all(names):
            raise ValueError(f"parameter 'safety.neighbours' must name robots, each once, "
                             f'got {names}')
        names = [n for n in names if n != self.robot]   # one list serves the whole team
        return Neighbours(names, self.safety, view['world_frame'], to_ns(view['pose_timeout']),
                          to_ns(view['max_future_stamp'])) if names else None

    def _now(self):
        return self.get_clock().now().nanoseconds

    def _steady(self):
        return self.steady.now().nanoseconds

    # -- faults: zero voltages on every path --------------------------------
    def _guarded(self, callback, what, on_error=None):
        """Wrap a callback: an exception becomes a latched fault (zeros, ERROR, disarmed)."""
        def run(*args):
            try:
                return callback(*args)
            except Exception as exc:   # noqa: B902 - every error must stop the wheels
                self.on_fault(what, exc)
                if on_error is not None:
                    return on_error(exc)
                if len(args) == 2 and isinstance(args[1], Trigger.Response):
                    args[1].success, args[1].message = False, f'internal error: {exc}'
                    return args[1]
                return None
        return run

    def on_fault(self, what, exc):
        """Publish zero voltages, latch the fault, report it (log + ERROR diagnostics)."""
        self.publish_zero()
        self.get_logger().error(f'{type(exc).__name__} in {what}: {exc}\n'
                                + ''.join(traceback.format_exception(exc)).rstrip())
        self.sup.fault(f'{type(exc).__name__} in {what}: {exc}')
        self._flush()

    def _arm(self, _request, response):
        answer = self.sup.arm()
        if answer.reset_controller:   # a fault may have left the controller's state broken
            c = self.controller
            self.controller, _ = build(self.params.view, float(c.rho[0]), float(c.theta[0]))
        response.success, response.message = answer.success, answer.message
        self._flush()
        return response

    def _on_team_stop(self, msg):
        if self.sup.team_stop(msg.data):
            self.publish_zero()
        self._flush()

    def _disarm(self, _request, response):
        answer = self.sup.disarm()
        self.publish_zero()
        response.success, response.message = answer.success, answer.message
        self._flush()
        return response

    # -- parameters: plain values to the rules of supervision.parameter_changes --------
    def _validate(self, parameters):
        """Reject a change the validation or the core builders refuse, with the reason."""
        names = tuple(p.name for p in parameters)
        view = self.params.candidate(parameters)
        c = self.controller
        try:
            self._pending_change = plan_change(names, view, c.rho[0], c.theta[0],
                                               self.sup.plan_formation)
        except (ValueError, KeyError, TypeError) as exc:
            self._pending_change = None
            return SetParametersResult(successful=False, reason=error_message(exc))
        # a valid change may still be refused while armed (safety parameters, a higher limit)
        reason = armed_refusal(names, view, self.params.view, self.sup.armed)
        if reason is not None:
            self._pending_change = None
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _apply(self, parameters):
        """Install the accepted change: new controller (state kept) and/or formation plan."""
        self.params.update(parameters)
        self.sup.limits = SafetyLimits.from_view(self.params.view)
        self.quaternion_tolerance = float(self.params.view['quaternion_tolerance'])
        change, self._pending_change = self._pending_change, None
        if change is not None:
            self.controller, lines = apply_change(change, self.controller, self.sup.schedule)
            write_logs(self.get_logger(), lines)

    # -- inputs: convert, ask the supervisor, act ---------------------------
    def _on_reference(self, msg):
        now, steady = self._now(), self._steady()
        self.sup.reference_publishers(self._reference_publishers(), steady, now)
        try:
            stamp, frame, ref = msg_to_reference(msg, self.quaternion_tolerance)
            error = None
        except ValueError as exc:
            stamp, frame, ref, error = None, None, None, str(exc)
        self._act(self.sup.on_reference(stamp, frame, ref, now, steady, error,
                                        leader_ns=reference_leader_ns(msg)))

    def _neighbour_callback(self, name):
        def callback(msg):
            self._on_neighbour_pose(name, msg)
        return callback

    def _on_neighbour_pose(self, name, msg):
        msg = self.to_pose_stamped(msg)
        stamp = time_to_ns(msg.header.stamp)
        try:
            stamp, frame, pose = msg_to_pose(msg, self.quaternion_tolerance)
            error = None
        except ValueError as exc:
            frame, pose, error = None, None, str(exc)
        self.take_neighbour_pose(name, stamp, frame, pose, error)

    def take_neighbour_pose(self, name, stamp, frame, pose, error=None, clocks=None):
        """
        Take a neighbour's pose (parsed, or ``error``): to the filter's neighbours, then act.

        ``clocks``: ``(node clock, steady clock)`` ns of the arrival (None: read them now).
        """
        now, steady = clocks or (self._now(), self._steady())
        self.neighbours.on_pose(name, stamp, frame, pose, now, steady, error)
        self._act(self.sup.neighbour_arrived(now, steady))

    def _on_pose(self, msg):
        msg = self.to_pose_stamped(msg)
        stamp = time_to_ns(msg.header.stamp)
        try:
            stamp, frame, pose = msg_to_pose(msg, self.quaternion_tolerance)
            error = None
        except ValueError as exc:
            frame, pose, error = None, None, str(exc)
        self.take_pose(stamp, frame, pose, error)

    def take_pose(self, stamp, frame, pose, error=None, clocks=None):
        """
        Take this robot's pose (parsed, or ``error`` with the stamp): the supervisor decides.

        ``clocks``: ``(node clock, steady clock)`` ns of the arrival (None: read them now;
        a team transport reads them once for all its followers).
        """
        now, steady = clocks or (self._now(), self._steady())
        if not self.sup.lockstep:   # lockstep stamps are simulated time, not this clock
            self.ages.add(now, stamp)
        self._act(self.sup.on_pose(stamp, frame, pose, now, steady, error))

    def _watchdog(self):
        """Timer at twice the control rate at most: time-outs and zero voltages."""
        tick = self.sup.watchdog(self._now(), self._steady())
        if tick.publish_zero:
            self.publish_zero()
        self._flush()
        if tick.period_ns is not None:
            with self.watchdog.handle:
                self.watchdog.handle.change_timer_period(tick.period_ns)
            self.watchdog.reset()

    def _act(self, decision):
        """Carry out a :class:`Decision` of the supervisor."""
        if decision.action is Action.CONTROL:
            self._control(decision)
        elif decision.action is Action.ZERO:
            self.publish_zero(decision.stamp_ns)
            self._publish_state(failsafe_state(to_s(decision.stamp_ns)))
        self._flush()

    def _flush(self):
        """Write the supervisor's log lines; diagnostics at once when the mode changed."""
        write_logs(self.get_logger(), self.sup.take_logs())
        if self.neighbours is not None:
            write_logs(self.get_logger(), self.neighbours.take_logs())
        if self.sup.take_mode_change():
            self._publish_diagnostics()

    def _control(self, d):
        c = self.controller
        c.set_formation(d.rho, d.theta, d.rates)
        pose = d.pose[None, :]
        if d.restart_observer:
            reinitialize(c, pose)
        ref = d.reference
        out = c.step(pose, ref.z, ref.z_dot, ref.z_ddot, d.dt)
        u_r, u_l = out.u_commanded[0]
        if not (math.isfinite(u_r) and math.isfinite(u_l)):
            self.publish_zero(d.stamp_ns)
            self._publish_state(failsafe_state(to_s(d.stamp_ns)))
            self.sup.fault(f'non-finite command {np.asarray(out.u_commanded[0]).tolist()}')
            return
        u = out.u[0]
        if self.safety.enabled:   # off: the law's voltages untouched (bit for bit)
            u = self._filter(d)
        # defence in depth, and the voltage ramp after arming
        u = check.clamp_voltages(u, c.voltage_limit * d.authority)
        self._publish_voltages(u, d.stamp_ns)
        row = pack_state(to_s(d.stamp_ns), out)
        row[INDEX['u_r']], row[INDEX['u_l']] = u   # what was sent (the ramp applied)
        self.last_row = row   # read by the diagnostics (unpacked at 1 Hz there)
        self._publish_state(row)
        self.sup.controlled(out.u_commanded[0], c.voltage_limit)

    def _filter(self, d):
        """Run the safety filter on the step just computed; return the filtered voltages."""
        c = self.controller
        if self.safety_filter is None or self.safety_filter[0] is not c:
            count = len(self.neighbours) if self.neighbours is not None else 0
            self.safety_filter = (c, SafetyFilter(self.safety, c, count))
            self._neighbour_rows = np.full((1, count, 4), np.nan)
        if d.neighbours is not None:
            self._neighbour_rows[0] = d.neighbours
        info = self.safety_filter[1].apply(c.inputs, c.outputs, self._neighbour_rows)[0]
        self.safety_report.add(STATUS_NAMES[int(info[K.I_STATUS])], info[K.I_MARGIN],
                               info[K.I_WALL_MARGIN], info[K.I_DU])
        return c.outputs[0, K.O_U:K.O_U + 2].copy()

    # -- outputs ------------------------------------------------------------
    def publish_zero(self, stamp_ns=None):
        """Command the wheels to stop (stamped ``stamp_ns``, the node clock's now if None)."""
        self._publish_voltages(np.zeros(2), stamp_ns)

    def _publish_voltages(self, u, stamp_ns=None):
        """
        Publish ``wheel_voltages`` and, while subscribed, ``wheel_voltages_stamped``.

        With the team transport the command goes into the team's ``/team/wheel_voltages``.
        """
        if self.team is None:
            self.pub.publish(voltages_to_msg(u, self.voltage_msg))
        else:
            self.team.command(self.command_names, u,
                              self._now() if stamp_ns is None else stamp_ns)
        if self.stamped_pub.get_subscription_count():
            stamp = self._now() if stamp_ns is None else stamp_ns
            self.stamped_pub.publish(voltages_to_joint_state(u, stamp, self.joint_names))

    def _publish_state(self, row):
        """Publish the controller state of one answered pose (skipped while unread)."""
        if self.state_record is not None:
            self.state_rows.append(row)
        if self.state_pub.get_subscription_count():
            self.state_pub.publish(Float64MultiArray(data=array('d', row)))

    def _on_diagnostics_timer(self):
        self.sup.reference_publishers(self._reference_publishers(), self._steady(),
                                      self._now())
        self._flush()
        self._publish_diagnostics()

    def _publish_diagnostics(self):
        mode, now = self.sup.mode, self._now()
        level, message = mode.level, self.sup.message
        aged = self.ages.warning(now, int(self.params.view['max_pose_age'] * 1e9))
        if aged is not None:
            level, message = max(level, WARN), f'{message}; {aged}'
        if (aged is not None) != self.age_warned:   # log when it starts and when it ends
            self.age_warned = aged is not None
            if aged is not None:
                self.get_logger().warning(aged)
            else:
                self.get_logger().info('pose age back within max_pose_age')
        ages = self.ages.summary(now)
        safety = self.safety_report.pairs(self.safety.enabled)
        if self.neighbours is not None:
            safety += neighbour_pairs(self.neighbours.summary(self.sup.prev_stamp),
                                      self.neighbours.counts)
        msg = diagnostic_msg(
            now, status_name(self.robot), self.robot, level, message, mode.value,
            unpack_state(self.last_row)
            if mode.reports_values and self.last_row is not None else {},
            (('armed', str(self.sup.armed).lower()), ('ready', str(self.sup.ready).lower()),
             ('team_stop', str(self.sup.team_stopped).lower()),
             ('reference_publishers', str(self._reference_publishers())),
             ('poses_repeated', str(self.sup.dropped['repeated'])),
             ('poses_out_of_order', str(self.sup.dropped['out_of_order'])),
             ('pose_age_p50_ms', 'nan' if ages is None else f'{ages[0] / 1e6:.3f}'),
             ('pose_age_max_ms', 'nan' if ages is None else f'{ages[1] / 1e6:.3f}'))
            + safety)
        refused = self.qos_reports.status()
        if refused is not None:
            msg.status.append(refused)
        self.diag_pub.publish(msg)

    def on_exit(self):
        """Stop the robot: publish zero voltages and wait briefly; write the state record."""
        self.publish_zero()
        (self.pub or self.team.pub).wait_for_all_acked(Duration(seconds=1.0))
        self.stamped_pub.wait_for_all_acked(Duration(seconds=1.0))
        if self.state_record is not None:   # after the zero voltages: they come first
            try:
                path = write_state_record(self.state_record, self.robot, self.state_rows)
            except OSError as exc:
                self.get_logger().error(f'controller states not written: {exc}')
            else:
                self.get_logger().info(f'{len(self.state_rows)} controller states written '
                                       f'to {path}')


def main(args=None):
    """Entry point of ``follower_controller``."""
    main_for(FollowerController, NAME)


if __name__ == '__main__':
    main()
