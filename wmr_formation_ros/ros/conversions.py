"""
Conversions between core arrays and the standard messages of the topic contract.

Stamps are integer nanoseconds (:mod:`wmr_formation_ros.core.timing`).  Parsing
functions raise :class:`ValueError` with a reason for malformed or non-finite
messages; the caller decides how to reject them.
"""

from array import array
import math

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, Transform, Twist
from nav_msgs.msg import Odometry
import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, MultiDOFJointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from ..core.leader import Reference
from ..core.timing import NS_PER_S, stamp_ns, to_s
from ..interface.diagnostics import DIAGNOSTIC_KEYS
from ..supervision.command_guard import check_command, CommandError, WHEEL_JOINTS
from ..supervision.validation import (check_voltage_command, position_of, QUATERNION_TOLERANCE,
                                      yaw_of)

LEADER_JOINT = 'leader'


def ns_to_time(ns):
    """Integer nanoseconds to ``builtin_interfaces/Time``."""
    ns = int(ns)
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def time_to_ns(stamp):
    """``builtin_interfaces/Time`` to integer nanoseconds."""
    return stamp_ns(stamp.sec, stamp.nanosec)


def _set_quaternion(q_msg, yaw):
    half = 0.5 * float(yaw)   # yaw_to_quaternion's operations, on one scalar
    q_msg.x, q_msg.y, q_msg.z, q_msg.w = 0.0, 0.0, math.sin(half), math.cos(half)


def _yaw(q_msg, what, tolerance):
    return yaw_of([q_msg.x, q_msg.y, q_msg.z, q_msg.w], tolerance, what)


def _finite(values, what):
    values = [float(v) for v in values]
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f'{what}: non-finite value {values}')
    return np.array(values)


def reference_to_msg(ref, stamp_ns, frame_id, leader_ns=None, msg=None):
    """
    Leader :class:`Reference` to a one-point ``MultiDOFJointTrajectory``.

    ``leader_ns``: the leader's own time of the reference (time since its start,
    excluding pauses), carried in the point's ``time_from_start`` (0 when None); the
    followers' scheduled formation changes run on it (``formation.changes.time``).
    ``msg``: a message this function built before, refilled and returned instead of a
    new one (the leader's publisher: no nested message construction per step).
    """
    if msg is None:
        msg = MultiDOFJointTrajectory()
        msg.joint_names = [LEADER_JOINT]
        msg.points = [MultiDOFJointTrajectoryPoint(transforms=[Transform()],
                                                   velocities=[Twist()],
                                                   accelerations=[Twist()])]
    stamp = msg.header.stamp
    stamp.sec, stamp.nanosec = divmod(int(stamp_ns), NS_PER_S)
    msg.header.frame_id = frame_id
    point = msg.points[0]
    pose = point.transforms[0]
    pose.translation.x, pose.translation.y = float(ref.p[0]), float(ref.p[1])
    _set_quaternion(pose.rotation, ref.p[2])
    for twist, values in ((point.velocities[0], ref.p_dot),
                          (point.accelerations[0], ref.p_ddot)):
        twist.linear.x, twist.linear.y = float(values[0]), float(values[1])
        twist.angular.z = float(values[2])
    leader_ns = 0 if leader_ns is None else max(int(leader_ns), 0)
    point.time_from_start.sec, point.time_from_start.nanosec = divmod(leader_ns, NS_PER_S)
    return msg


def reference_leader_ns(msg):
    """Return the leader time (ns) of a reference (its point's ``time_from_start``), or None."""
    if len(msg.points) != 1:
        return None
    d = msg.points[0].time_from_start
    return int(d.sec) * NS_PER_S + int(d.nanosec)


def msg_to_reference(msg, quaternion_tolerance=QUATERNION_TOLERANCE):
    """Parse a leader reference; return ``(stamp_ns, frame_id, Reference)``."""
    if len(msg.points) != 1:
        raise ValueError(f'reference: expected exactly one point, got {len(msg.points)}')
    point = msg.points[0]
    if len(point.transforms) != 1 or len(point.velocities) != 1 \
            or len(point.accelerations) != 1:
        raise ValueError('reference: the point needs one transform, velocity and acceleration')
    stamp = time_to_ns(msg.header.stamp)
    tr, vel, acc = point.transforms[0], point.velocities[0], point.accelerations[0]
    p = position_of([tr.translation.x, tr.translation.y, 0.0], 'reference position')
    p[2] = _yaw(tr.rotation, 'reference', quaternion_tolerance)
    p_dot = _finite([vel.linear.x, vel.linear.y, vel.angular.z], 'reference velocity')
    p_ddot = _finite([acc.linear.x, acc.linear.y, acc.angular.z], 'reference acceleration')
    return stamp, msg.header.frame_id, Reference(to_s(stamp), p, p_dot, p_ddot)


def pose_to_msg(pose, stamp_ns, frame_id):
    """Pose ``(x, y, phi)`` to ``PoseStamped``."""
    msg = PoseStamped()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.pose.position.x, msg.pose.position.y = float(pose[0]), float(pose[1])
    _set_quaternion(msg.pose.orientation, pose[2])
    return msg


def msg_to_pose(msg, quaternion_tolerance=QUATERNION_TOLERANCE):
    """Parse ``PoseStamped``; return ``(stamp_ns, frame_id, pose (3,))``."""
    position = msg.pose.position
    pose = position_of([position.x, position.y, 0.0], 'pose position')
    if not math.isfinite(position.z):
        raise ValueError('pose position: non-finite z')
    pose[2] = _yaw(msg.pose.orientation, 'pose', quaternion_tolerance)
    return time_to_ns(msg.header.stamp), msg.header.frame_id, pose


POSE_TYPES = ('geometry_msgs/msg/PoseStamped', 'nav_msgs/msg/Odometry',
              'geometry_msgs/msg/PoseWithCovarianceStamped')


def pose_message(pose_type):
    """
    Return ``(message class, to_pose_stamped)`` of a follower's ``pose_type``.

    ``to_pose_stamped`` turns a received message into a ``PoseStamped`` (same header and
    pose; an ``Odometry``'s twist and a covariance are not used); ValueError naming the
    parameter for another type.
    """
    if pose_type == POSE_TYPES[0]:
        return PoseStamped, _same
    if pose_type == POSE_TYPES[1]:
        return Odometry, _pose_of_stamped_covariance
    if pose_type == POSE_TYPES[2]:
        return PoseWithCovarianceStamped, _pose_of_stamped_covariance
    raise ValueError(f"parameter 'pose_type' must be one of {', '.join(POSE_TYPES)}, "
                     f'not {pose_type!r}')


def _same(msg):
    return msg


def _pose_of_stamped_covariance(msg):
    return PoseStamped(header=msg.header, pose=msg.pose.pose)


def team_poses_to_msg(poses, stamp_ns, frame_id, robots, msg=None):
    """
    Poses ``(N, 3)`` of ``robots`` to ``/team/poses`` (``MultiDOFJointState``).

    ``joint_names`` = ``robots``, ``transforms[i]`` = robot i's pose (translation x, y;
    yaw quaternion), twist and wrench empty.  ``msg``: a message this function built
    before for the same robots, refilled and returned (no message construction per step).
    """
    if msg is None:
        msg = MultiDOFJointState(joint_names=list(robots),
                                 transforms=[Transform() for _ in robots])
    stamp = msg.header.stamp
    stamp.sec, stamp.nanosec = divmod(int(stamp_ns), NS_PER_S)
    msg.header.frame_id = frame_id
    for transform, pose in zip(msg.transforms, poses):
        transform.translation.x, transform.translation.y = float(pose[0]), float(pose[1])
        half = 0.5 * float(pose[2])   # _set_quaternion's operations (z and w only)
        transform.rotation.z, transform.rotation.w = math.sin(half), math.cos(half)
    return msg


def team_pose_at(msg, i, quaternion_tolerance=QUATERNION_TOLERANCE):
    """Parse entry ``i`` of ``/team/poses``; return the pose (3,) (ValueError as a pose's)."""
    if len(msg.transforms) != len(msg.joint_names):
        raise ValueError(f'team poses: {len(msg.joint_names)} names but '
                         f'{len(msg.transforms)} transforms')
    translation = msg.transforms[i].translation
    pose = position_of([translation.x, translation.y, 0.0], 'pose position')
    if not math.isfinite(translation.z):
        raise ValueError('pose position: non-finite z')
    pose[2] = _yaw(msg.transforms[i].rotation, 'pose', quaternion_tolerance)
    return pose


def team_voltages_to_msg(names, efforts, stamp_ns, msg=None):
    """
    Commands of several robots to ``/team/wheel_voltages`` (``JointState``).

    ``names``/``efforts``: two entries per robot (:func:`..supervision.team_transport.
    command_names`, right wheel first, volts); ``header.stamp`` = ``stamp_ns``.
    """
    msg = JointState() if msg is None else msg
    msg.name, msg.effort = list(names), array('d', efforts)
    stamp = msg.header.stamp
    stamp.sec, stamp.nanosec = divmod(int(stamp_ns), NS_PER_S)
    return msg


def voltages_to_msg(u, msg=None):
    """
    Wheel voltages ``(u_right, u_left)`` to ``Float64MultiArray``.

    ``msg``: a message to fill and return instead of a new one (a publisher's
    preallocated message: no message construction per control period).
    """
    if msg is None:
        return Float64MultiArray(data=[float(u[0]), float(u[1])])
    msg.data = array('d', (float(u[0]), float(u[1])))
    return msg


def msg_to_voltages(msg):
    """Parse wheel voltages; raise ``ValueError`` unless exactly two finite values."""
    reason = check_voltage_command(msg.data)
    if reason is not None:
        raise ValueError(f'wheel_voltages: {reason}')
    return np.asarray(msg.data, dtype=float)


def voltages_to_joint_state(u, stamp_ns, joint_names=WHEEL_JOINTS):
    """
    Wheel voltages to the stamped command (``wheel_voltages_stamped``, ``JointState``).

    ``header.stamp`` = ``stamp_ns`` (the pose the command answers), ``frame_id`` empty,
    ``name`` = ``joint_names`` (right wheel first), ``effort`` = ``(u_right, u_left)`` in V,
    position and velocity empty.
    """
    msg = JointState(name=list(joint_names), effort=[float(u[0]), float(u[1])])
    msg.header.stamp = ns_to_time(stamp_ns)
    return msg


def joint_state_to_voltages(msg, joint_names=WHEEL_JOINTS):
    """
    Parse a stamped command; return ``(stamp_ns, voltages (2,))``.

    Raises :class:`~.command_guard.CommandError` (a ``ValueError`` with the
    :class:`~.command_guard.Reject` reason) unless it names ``joint_names`` in that
    order, leaves position and velocity empty and holds two finite efforts.
    """
    problem = check_command(msg.effort, msg.name, joint_names, msg.position, msg.velocity)
    if problem is not None:
        raise CommandError(problem[0], f'wheel_voltages_stamped: {problem[1]}')
    return time_to_ns(msg.header.stamp), np.asarray(msg.effort, dtype=float)


def odometry_msg(pose, twist, stamp_ns, frame_id, child_frame_id):
    """Convert the true pose and body twist ``(v_1, v_2)`` to ``nav_msgs/Odometry``."""
    msg = Odometry()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    msg.pose.pose.position.x, msg.pose.pose.position.y = float(pose[0]), float(pose[1])
    _set_quaternion(msg.pose.pose.orientation, pose[2])
    msg.twist.twist.linear.x = float(twist[0])
    msg.twist.twist.angular.z = float(twist[1])
    return msg


def clock_msg(ns):
    """``rosgraph_msgs/Clock`` at ``ns``."""
    return Clock(clock=ns_to_time(ns))


# controller-state field -> diagnostics key (docs/diagnostics.md)
DIAGNOSTIC_FIELDS = {'u_right_commanded': 'u_r_cmd', 'u_left_commanded': 'u_l_cmd'}


def diagnostic_msg(stamp_ns, name, robot, level, message, state, values, extra=()):
    """
    Build a one-status ``DiagnosticArray``.

    ``values`` is ``{field: float}`` of the controller state (or empty); ``state``
    one of :data:`wmr_formation_ros.interface.diagnostics.STATES`; the key-values are
    :data:`wmr_formation_ros.interface.diagnostics.DIAGNOSTIC_KEYS`, then the ``(key, text)``
    pairs of ``extra``.
    """
    status = DiagnosticStatus(level=bytes([int(level)]), name=name, message=message,
                              hardware_id=robot)
    pairs = []
    for key in DIAGNOSTIC_KEYS:
        if key == 'state':
            pairs.append(KeyValue(key='state', value=state))
            continue
        value = values.get(DIAGNOSTIC_FIELDS.get(key, key), float('nan'))
        pairs.append(KeyValue(key=key, value=f'{value:.6g}'))
    pairs += [KeyValue(key=key, value=str(text)) for key, text in extra]
    status.values = pairs
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = ns_to_time(stamp_ns)
    return msg
