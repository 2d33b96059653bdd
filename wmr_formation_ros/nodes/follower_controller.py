"""
Follower controller node: pose + leader reference in, wheel voltages out.

One instance per robot, in the robot's namespace (``-r __ns:=/follower_1``).
Subscribes ``pose`` (PoseStamped, sensor-data QoS) and ``/leader/reference``
(MultiDOFJointTrajectory, reliable transient local); publishes ``wheel_voltages``
(Float64MultiArray ``[u_right, u_left]``, reliable) once per accepted or rejected
pose.  The control law is :func:`wmr_formation_ros.core.controllers.build_controller`;
this node only converts messages, holds parameters and calls it.

Lockstep (``lockstep: true``): a pose is processed only once a reference with a
stamp at or after the pose stamp has arrived, so a simulated run is
deterministic; otherwise the newest reference is extrapolated to the pose stamp.
"""

from collections import deque

from geometry_msgs.msg import PoseStamped
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ..core.controllers import build_controller
from ..core.timing import step_seconds, to_s
from ..ros import qos
from ..ros.controller_state import transfer_state
from ..ros.conversions import msg_to_pose, msg_to_reference, voltages_to_msg
from ..ros.parameters import BIG, ParameterSet, shipped_specs, Spec
from ..ros.runtime import error_message, FormationNode, main_for

NAME = 'follower_controller'
THROTTLE_S = 1.0


def follower_specs():
    """Parameters of the follower controller node (name -> Spec)."""
    specs = shipped_specs('voltage_limit', 'robot', 'observer', 'rbf', 'controller', 'proposed',
                          'comparison')
    specs['world_frame'] = Spec(
        'frame_id required on poses and references (REP 105 world frame)', read_only=True)
    specs.update({
        'formation.rho': Spec('m, formation distance rho of this follower (> 0)',
                              ptype=Parameter.Type.DOUBLE, required=True,
                              bounds=(0.0, BIG)),
        'formation.theta': Spec('rad, formation angle theta of this follower (|theta| < pi/2)',
                                ptype=Parameter.Type.DOUBLE, required=True,
                                bounds=(-np.pi / 2, np.pi / 2)),
        'lockstep': Spec('wait for a reference at least as new as each pose (simulation)',
                         ptype=Parameter.Type.BOOL, default=False, read_only=True),
    })
    return specs


def build(view):
    """Build (and thereby validate) the controller of one follower from its view."""
    rho, theta = float(view['formation.rho']), float(view['formation.theta'])
    if not rho > 0.0:
        raise ValueError(f"parameter 'formation.rho' must be positive, got {rho}")
    if not abs(theta) < np.pi / 2:
        raise ValueError(f"parameter 'formation.theta' must satisfy |theta| < pi/2 "
                         f'(det J = rho cos theta != 0), got {theta}')
    return build_controller(view, [rho], [theta])


class FollowerController(FormationNode):
    """ROS wrapper of one follower's formation controller."""

    def __init__(self):
        super().__init__(NAME)
        self.params = ParameterSet(self, follower_specs())
        self.world_frame = self.params.view['world_frame']
        self.lockstep = bool(self.params.view['lockstep'])
        self.controller = build(self.params.view)
        self._pending_change = None
        self.prev_stamp = None        # stamp of the last accepted pose
        self.references = deque(maxlen=64)   # (stamp_ns, Reference), increasing stamps
        self.reference_error = None   # why the newest reference was rejected
        self.pending_pose = None      # lockstep: (stamp_ns, pose) waiting for its reference
        self.pub = self.create_publisher(Float64MultiArray, 'wheel_voltages', qos.VOLTAGES)
        self.create_subscription(MultiDOFJointTrajectory, '/leader/reference',
                                 self._on_reference, qos.REFERENCE_SUB)
        self.create_subscription(PoseStamped, 'pose', self._on_pose, qos.POSE)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self.get_logger().info(
            f'{self.controller.name} controller, rho={self.params.view["formation.rho"]} '
            f'theta={self.params.view["formation.theta"]}, lockstep={self.lockstep}')

    # -- parameters ---------------------------------------------------------
    def _validate(self, parameters):
        """Reject a change the core builders refuse, with their reason."""
        try:
            self._pending_change = ([p.name for p in parameters],
                                    build(self.params.candidate(parameters)))
        except (ValueError, KeyError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=error_message(exc))
        return SetParametersResult(successful=True)

    def _apply(self, parameters):
        """Install the controller built for the accepted change, keeping its state."""
        self.params.update(parameters)
        if self._pending_change is None:
            return
        changed, new = self._pending_change
        self._pending_change = None
        kept = transfer_state(self.controller, new, changed)
        self.controller = new
        self.get_logger().info(f'parameters {changed} applied '
                               f'({"state kept" if kept else "controller restarted"})')

    # -- inputs -------------------------------------------------------------
    def _warn(self, text):
        self.get_logger().warning(text, throttle_duration_sec=THROTTLE_S)

    def _reject_pose(self, reason):
        """Reject the current pose: warn (throttled) and command zero voltages."""
        self._warn(f'rejected: {reason}; publishing zero voltages')
        self.publish_zero()

    def publish_zero(self):
        """Command the wheels to stop."""
        self.pub.publish(voltages_to_msg(np.zeros(2)))

    def _on_reference(self, msg):
        try:
            stamp, frame, ref = msg_to_reference(msg)
        except ValueError as exc:
            self.reference_error = str(exc)
            self._warn(f'reference rejected: {exc}')
            return self._flush_pending()
        if frame != self.world_frame:
            self.reference_error = f'reference frame {frame!r} is not {self.world_frame!r}'
            self._warn(self.reference_error)
            return self._flush_pending()
        if self.references and stamp <= self.references[-1][0]:
            self._warn(f'reference rejected: stamp {stamp} ns not after '
                       f'{self.references[-1][0]} ns')
            return None
        self.reference_error = None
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
            return self._reject_pose(self.reference_error)
        if self.references and self.references[-1][0] >= stamp:
            self.pending_pose = None
            self._control(stamp, pose)

    def _on_pose(self, msg):
        try:
            stamp, frame, pose = msg_to_pose(msg)
        except ValueError as exc:
            return self._reject_pose(str(exc))
        if frame != self.world_frame:
            return self._reject_pose(f'pose frame {frame!r} is not {self.world_frame!r}')
        if self.lockstep and stamp == self.prev_stamp:
            return None   # re-sent step, already answered (the answer is reliable)
        if self.prev_stamp is not None and stamp <= self.prev_stamp:
            return self._reject_pose(f'pose stamp {stamp} ns not after {self.prev_stamp} ns')
        if self.reference_error is not None:
            return self._reject_pose(self.reference_error)
        if self.lockstep:
            self.pending_pose = (stamp, pose)
            return self._flush_pending()
        if not self.references:
            return self._reject_pose('no reference received yet')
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
        dt = 0.0 if self.prev_stamp is None else step_seconds(stamp, self.prev_stamp)
        out = self.controller.step(pose[None, :], ref.z, ref.z_dot, ref.z_ddot, dt)
        self.prev_stamp = stamp
        self.pub.publish(voltages_to_msg(out.u[0]))

    def on_exit(self):
        """Stop the robot: publish zero voltages and wait briefly for delivery."""
        self.publish_zero()
        self.pub.wait_for_all_acked(Duration(seconds=1.0))


def main(args=None):
    """Entry point of ``follower_controller``."""
    main_for(FollowerController, NAME)


if __name__ == '__main__':
    main()
