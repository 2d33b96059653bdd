"""
Command guard node: runs on the robot between the follower and the motor driver.

One instance per robot, in the robot's namespace
(``command_guard --ros-args -r __ns:=/follower_1``).  Subscribes the follower's
``wheel_voltages_stamped`` (``sensor_msgs/JointState``: ``header.stamp`` = the pose the
command answers, ``name`` = ``joint_names``, ``effort`` = ``[u_right, u_left]`` V) or,
with ``input: unstamped``, ``wheel_voltages`` (``Float64MultiArray``: no stamp, so a
stale command cannot be detected, only the receive-time time-out applies; the node
says so at start-up).  It publishes the guarded command on ``motor_voltages``
(``std_msgs/Float64MultiArray [u_right, u_left]``, what ros2_control's
``forward_command_controller`` takes: remap it to ``/<r>/<controller>/commands`` or to
the driver's topic) at once on every accepted command and on every tick of its own
timer at ``rate`` Hz (the time-out, the slew limit, a stream for drivers that expect
one), its state on ``/diagnostics`` (name ``<robot>/command_guard``, about 1 Hz and on
every change) and zero voltages on exit (SIGINT, SIGTERM, an error).

The rules -- reject malformed, non-finite, stale, out-of-order and future commands,
hard limit, slew limit, time-out to zero at once -- are
:class:`~wmr_formation_ros.supervision.command_guard.CommandGuard` (ROS-free, unit-tested).
Stamps are compared with the node clock (synchronise the robot's clock with the
follower's, chrony); time-outs and the slew limit run on the steady clock.  Every
parameter is read-only: restart the guard to change one (it publishes zero on exit).
docs/hardware.md, "The command guard on the robot".
"""

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ..core.timing import to_s
from ..interface import contract
from ..ros import qos
from ..ros.conversions import joint_state_to_voltages, voltages_to_msg
from ..ros.graph_report import status_array
from ..ros.parameters import ParameterSet
from ..ros.runtime import FormationNode, main_for, write_logs
from ..ros.specs import guard_specs
from ..supervision import command_guard as cg

NAME = 'command_guard'
OUTPUT_TOPIC = 'motor_voltages'   # relative: /<robot>/motor_voltages
DIAGNOSTICS_PERIOD_S = 1.0
T = Parameter.Type


class CommandGuardNode(FormationNode):
    """ROS wrapper of :class:`~wmr_formation_ros.supervision.command_guard.CommandGuard`."""

    def __init__(self):
        super().__init__(NAME)
        self.params = ParameterSet(self, guard_specs())
        view = self.params.view
        limits = cg.GuardLimits.from_view(view)   # ValueError naming the parameter
        self.robot = self.get_namespace().strip('/') or NAME
        self.stamped = view['input'] == 'stamped'
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.guard = cg.CommandGuard(limits, view['joint_names'], self._steady())
        self.rejected_reported = 0
        self.pub = self.create_publisher(Float64MultiArray, OUTPUT_TOPIC, qos.VOLTAGES)
        self.diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS.name,
                                              qos.DIAGNOSTICS)
        if self.stamped:
            topic = contract.WHEEL_VOLTAGES_STAMPED
            self.sub = self.create_subscription(JointState, topic.name, self._on_stamped,
                                                qos.requested(topic))
        else:
            topic = contract.WHEEL_VOLTAGES
            self.sub = self.create_subscription(Float64MultiArray, topic.name,
                                                self._on_unstamped, qos.requested(topic))
        self.create_timer(1.0 / view['rate'], self._on_tick, clock=self.steady)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics, clock=self.steady)
        self.get_logger().info(
            f'{self.sub.topic_name} -> {self.pub.topic_name}: command_timeout '
            f'{view["command_timeout"]} s, max_command_age {view["max_command_age"]} s, '
            f'slew_rate {view["slew_rate"]} V/s, voltage_limit {view["voltage_limit"]} V, '
            f'{view["rate"]} Hz')
        if not self.stamped:
            self.get_logger().warning(
                'input: unstamped (Float64MultiArray): STALE COMMANDS CANNOT BE DETECTED, '
                'only the receive-time time-out applies; prefer input: stamped '
                '(wheel_voltages_stamped)')

    def _now(self):
        return self.get_clock().now().nanoseconds

    def _steady(self):
        return self.steady.now().nanoseconds

    # -- inputs --------------------------------------------------------------
    def _on_stamped(self, msg):
        now, steady = self._now(), self._steady()
        try:
            stamp, u = joint_state_to_voltages(msg, self.guard.joint_names)
        except cg.CommandError as exc:
            self._answer(self.guard.reject(exc.kind, str(exc), steady))
            return
        self._answer(self.guard.on_command(stamp, u, now, steady))

    def _on_unstamped(self, msg):
        self._answer(self.guard.on_command(None, msg.data, self._now(), self._steady()))

    def _on_tick(self):
        self._answer(self.guard.tick(self._steady()))

    def _answer(self, output):
        if output is not None:
            self.pub.publish(voltages_to_msg(output.u))
        self._flush()

    def _flush(self):
        write_logs(self.get_logger(), self.guard.take_logs())
        if self.guard.take_state_change():
            self._publish_diagnostics()

    # -- outputs ---------------------------------------------------------------
    def _publish_diagnostics(self):
        g, steady = self.guard, self._steady()
        rejected = g.rejected()
        recent = rejected - self.rejected_reported
        self.rejected_reported = rejected
        message = g.state.value
        if recent:
            message += f'; {recent} commands rejected since the last report'
        silent = g.silent_ns(steady)
        values = [('state', g.state.value), ('input', 'stamped' if self.stamped else
                                             'unstamped (stale commands not detectable)'),
                  ('u_right', f'{g.output[0]:.6g}'), ('u_left', f'{g.output[1]:.6g}'),
                  ('since_last_command_ms',
                   'nan' if silent is None else f'{to_s(silent) * 1e3:.1f}'),
                  ('last_command_age_ms',
                   'nan' if g.last_age_ns is None else f'{to_s(g.last_age_ns) * 1e3:.3f}')]
        values += [(f'rejected_{r.value}', g.counts[r.value]) for r in cg.Reject]
        values += [(key, g.counts[key]) for key in ('accepted', 'timeouts', 'clamped',
                                                    'slew_limited')]
        self.diag_pub.publish(status_array(self._now(), f'{self.robot}/{NAME}', self.robot,
                                           g.level(recent), message, values))

    def on_exit(self):
        """Stop the motors: publish zero voltages and wait briefly for the driver."""
        self.pub.publish(voltages_to_msg((0.0, 0.0)))
        self.pub.wait_for_all_acked(Duration(seconds=1.0))


def main(args=None):
    """Entry point of ``command_guard``."""
    main_for(CommandGuardNode, NAME)


if __name__ == '__main__':
    main()
