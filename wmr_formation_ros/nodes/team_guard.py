"""
Team guard node: the team-level monitor and the authority of the team stop (issue #19).

One instance per team (node name ``team_guard``, global names).  Subscribes every
robot's ``/<robot>/pose`` (``pose_type`` like the follower; sensor-data compatible:
best effort + volatile, so every publisher matches; a lab remaps these absolute names
with ordinary ROS remap rules, ``-r /robot_1/pose:=/vrpn_mocap/robot_1/pose``),
``/<robot>/wheel_voltages`` (only their arrival counts) and ``/team/heartbeat``; publishes
``/team/estop`` (``std_msgs/Bool``, reliable + transient local, depth 1: true = stopped,
false = released) at start and on every change, and the team's state on ``/diagnostics``
(name ``team_guard``: ERROR while stopped by a violation, WARN while stopped by request
or since the start, OK when released; keys ``state``, ``reason``, ``violations``) about
once a second and on every change.  Services (``std_srvs/Trigger``): ``/team/stop``
latches the stop, ``/team/release`` clears it (refused with the reason while a
violation persists).

The decisions are :class:`~wmr_formation_ros.supervision.team_guard.TeamGuard` (ROS-free,
unit-tested); this node converts messages, holds the (read-only) parameters, publishes
and logs.  An exception in a callback latches the stop (the guard keeps running); on
exit (SIGINT/SIGTERM) the guard publishes true: without its authority the team stops.
"""

import traceback

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter
from std_msgs.msg import Bool, Empty, Float64MultiArray
from std_srvs.srv import Trigger

from ..interface import contract
from ..ros import qos
from ..ros.conversions import pose_message, time_to_ns
from ..ros.graph_report import QoSReports, status_array
from ..ros.parameters import ParameterSet
from ..ros.runtime import FormationNode, main_for, write_logs
from ..ros.specs import team_guard_specs
from ..supervision import validation as check
from ..supervision.team_guard import check_robots, GuardLimits, TeamGuard

NAME = 'team_guard'
DIAGNOSTICS_PERIOD_S = 1.0
TICK_S = 0.05          # s, period of the time-out checks (pose, command, heartbeat)
REJECT_THROTTLE_S = 5.0
D, DA, B, S = (Parameter.Type.DOUBLE, Parameter.Type.DOUBLE_ARRAY, Parameter.Type.BOOL,
               Parameter.Type.STRING)


class TeamGuardNode(FormationNode):
    """ROS wrapper of :class:`~wmr_formation_ros.supervision.team_guard.TeamGuard`."""

    def __init__(self):
        super().__init__(NAME)
        self.params = ParameterSet(self, team_guard_specs())
        view = self.params.view
        robots = check_robots(view['robots'])
        limits = GuardLimits.from_view(view)
        self.world_frame = view['world_frame']
        self.quaternion_tolerance = float(view['quaternion_tolerance'])
        pose_class, self.to_pose_stamped = pose_message(view['pose_type'])
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        topics = {r: self.resolve_topic_name(contract.POSE.of(r)) for r in robots}
        self.guard = TeamGuard(robots, limits, self._now(), view['start_stopped'], topics)
        self.rejected = {}     # robot -> (count, steady ns of the last log)
        self.estop_pub = self.create_publisher(Bool, contract.TEAM_ESTOP.name,
                                               qos.of(contract.TEAM_ESTOP))
        self.diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS.name,
                                              qos.DIAGNOSTICS)
        self.published = None      # revision of the guard last published
        self._last_stopped = None  # the value last published on /team/estop
        self.qos_reports = QoSReports(self, f'{NAME}: QoS', 'team', self._publish_diagnostics)
        guard = self._guarded
        for robot in robots:
            self.create_subscription(
                pose_class, contract.POSE.of(robot),
                guard(lambda msg, r=robot: self._on_pose(r, msg), f'the pose callback of {robot}'),
                **self.qos_reports.subscription_kwargs(contract.requested(contract.POSE),
                                                       contract.POSE.of(robot)))
            self.create_subscription(
                Float64MultiArray, contract.WHEEL_VOLTAGES.of(robot),
                guard(lambda _msg, r=robot: self.guard.on_command(r, self._now()),
                      f'the command callback of {robot}'),
                **self.qos_reports.subscription_kwargs(
                    contract.requested(contract.WHEEL_VOLTAGES),
                    contract.WHEEL_VOLTAGES.of(robot)))
        self.create_subscription(
            Empty, contract.TEAM_HEARTBEAT.name,
            guard(lambda _msg: self.guard.on_heartbeat(self._now()), 'the heartbeat callback'),
            **self.qos_reports.subscription_kwargs(contract.requested(contract.TEAM_HEARTBEAT)))
        self.create_service(Trigger, contract.TEAM_STOP_SERVICE,
                            guard(self._stop, contract.TEAM_STOP_SERVICE))
        self.create_service(Trigger, contract.TEAM_RELEASE_SERVICE,
                            guard(self._release, contract.TEAM_RELEASE_SERVICE))
        self.create_timer(TICK_S, guard(lambda: self.guard.tick(self._now()), 'the tick'))
        self.create_timer(DIAGNOSTICS_PERIOD_S, guard(self._publish_diagnostics,
                                                      'the diagnostics timer'),
                          clock=self.steady)
        self.get_logger().info(
            f'guarding {list(robots)}: arena x {list(limits.arena[0:2])}, y '
            f'{list(limits.arena[2:4])} m (margin included), min_distance '
            f"{limits.min_distance:g} m, heartbeat_timeout {view['heartbeat_timeout']:g} s; "
            + ('stopped (call /team/release)' if self.guard.stopped else 'released'))
        self._flush()

    def _now(self):
        return self.get_clock().now().nanoseconds

    def _guarded(self, callback, what):
        """Wrap a callback: an exception latches the team stop, then the node goes on."""
        def run(*args):
            try:
                return callback(*args)
            except Exception as exc:   # noqa: B902 - an error must not release anything
                self.get_logger().error(f'{type(exc).__name__} in {what}: {exc}\n'
                                        + ''.join(traceback.format_exception(exc)).rstrip())
                self.guard.stop(f'internal error in the team guard ({what}: {exc})',
                                self._now())
                if len(args) == 2 and isinstance(args[1], Trigger.Response):
                    args[1].success, args[1].message = False, f'internal error: {exc}'
                    return args[1]
                return None
            finally:
                self._flush()
        return run

    # -- inputs -------------------------------------------------------------
    def _on_pose(self, robot, msg):
        now = self._now()
        msg = self.to_pose_stamped(msg)
        p, q = msg.pose.position, msg.pose.orientation
        try:
            error = check.frame_error(msg.header.frame_id, self.world_frame, 'pose')
            if error is not None:
                raise ValueError(error)
            position = check.position_of([p.x, p.y, p.z], 'pose position')
            quaternion = [q.x, q.y, q.z, q.w]
            check.yaw_of(quaternion, self.quaternion_tolerance, 'pose')
        except ValueError as exc:
            self._reject(robot, str(exc))
            return
        self.guard.on_pose(robot, time_to_ns(msg.header.stamp), position, quaternion, now)

    def _reject(self, robot, reason):
        """Log a rejected pose, throttled per robot (nothing else: it is not a pose)."""
        count, last = self.rejected.get(robot, (0, None))
        steady = self.steady.now().nanoseconds
        if last is None or steady - last >= REJECT_THROTTLE_S * 1e9:
            self.get_logger().warning(f'pose of {robot} rejected ({count + 1} so far): '
                                      f'{reason}')
            last = steady
        self.rejected[robot] = (count + 1, last)

    def _stop(self, _request, response):
        answer = self.guard.stop('stopped by /team/stop', self._now())
        response.success, response.message = answer.success, answer.message
        return response

    def _release(self, _request, response):
        answer = self.guard.release(self._now())
        response.success, response.message = answer.success, answer.message
        return response

    # -- outputs ------------------------------------------------------------
    def _flush(self):
        """Write the guard's log lines; publish the latch and diagnostics on a change."""
        write_logs(self.get_logger(), self.guard.take_logs())
        if self.published != self.guard.revision:
            stopped = self.guard.stopped
            if self._last_stopped != stopped:
                self.estop_pub.publish(Bool(data=stopped))
                self._last_stopped = stopped
            self.published = self.guard.revision
            self._publish_diagnostics()

    def _publish_diagnostics(self):
        g = self.guard
        state = g.state.value
        message = f'{state}: {g.reason}' if g.reason else state
        msg = status_array(self._now(), NAME, 'team', g.level(), message,
                           (('state', state), ('reason', g.reason),
                            ('violations', g.describe_violations()),
                            ('stops', g.stops),
                            ('dropped_poses', sum(g.dropped.values())
                             + sum(c for c, _ in self.rejected.values()))))
        refused = self.qos_reports.status()
        if refused is not None:
            msg.status.append(refused)
        self.diag_pub.publish(msg)

    def on_exit(self):
        """Publish the stop: the team must not move without its guard."""
        if not self.guard.stopped:
            self.get_logger().warning('team guard exiting: publishing the team stop')
        self.estop_pub.publish(Bool(data=True))


def main(args=None):
    """Entry point of ``team_guard``."""
    main_for(TeamGuardNode, NAME)


if __name__ == '__main__':
    main()
