"""
Formation visualizer node: ``visualization_msgs/MarkerArray`` on ``/formation/markers``.

Subscribes ``/<robot>/ground_truth`` (``source: ground_truth``, simulation) or
``/<robot>/pose`` (``source: pose``, hardware) of every robot in ``robots`` and
``/leader/reference``; publishes at ``rate`` Hz (wall clock) in ``world_frame``:

* ``robots`` (ARROW, id i): the robot's pose;
* ``trails`` (LINE_STRIP, id i): its last ``trail_length`` positions;
* ``slots`` (SPHERE, id i): where its axle midpoint must be for the formation,
  ``p_leader - rho_i (cos(phi_i + theta_i), sin(phi_i + theta_i))`` with the robot's
  own heading ``phi_i`` -- eq. (9) with ``z_i = p_leader``;
* ``outputs`` (SPHERE, id i): its output point ``z_i = h(p_i)`` of eq. (9), which
  must coincide with the leader;
* ``leader`` (ARROW, id 0) and ``leader_path`` (LINE_STRIP, id 0).

``formation_rho`` / ``formation_theta`` hold the formation vectors in the order of
``robots`` (the bringup and the launch file pass them from the team config).  When the
followers' poses are remapped (``--remap``), the bringup and the launch file give this
node the same topics with fully qualified remaps (``-r /follower_1/pose:=/mocap/...``,
:func:`wmr_formation_ros.interface.remaps.observer_remaps`).
"""

from collections import deque

from geometry_msgs.msg import Point, PoseStamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.clock import Clock, ClockType
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from ..core.formation import output
from ..core.geometry import yaw_to_quaternion
from ..interface import contract
from ..ros import qos
from ..ros.conversions import msg_to_pose, msg_to_reference, ns_to_time
from ..ros.parameters import ParameterSet
from ..ros.runtime import FormationNode, main_for
from ..ros.specs import visualizer_specs

NAME = 'formation_visualizer'
TOPIC = contract.MARKERS.name
COLORS = ((0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16),
          (0.58, 0.4, 0.74), (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5))


def slot_positions(leader_xy, poses, rho, theta):
    """Axle-midpoint slots ``p_leader - rho (cos(phi + theta), sin(phi + theta))`` (N, 2)."""
    poses = np.asarray(poses, dtype=float)
    return np.asarray(leader_xy, dtype=float)[None, :2] - (output(poses, rho, theta)
                                                           - poses[:, :2])


def _marker(ns, mid, mtype, frame, stamp, rgb, alpha=1.0, scale=(0.1, 0.1, 0.1)):
    m = Marker()
    m.header.frame_id = frame
    m.header.stamp = stamp
    m.ns, m.id, m.type, m.action = ns, mid, mtype, Marker.ADD
    m.scale.x, m.scale.y, m.scale.z = scale
    m.color.r, m.color.g, m.color.b, m.color.a = (*rgb, alpha)
    m.pose.orientation.w = 1.0
    return m


def _place(m, x, y, yaw=None):
    m.pose.position.x, m.pose.position.y = float(x), float(y)
    if yaw is not None:
        q = yaw_to_quaternion(yaw)
        o = m.pose.orientation
        o.x, o.y, o.z, o.w = (float(c) for c in q)


class FormationVisualizer(FormationNode):
    """Draws the team, the leader and the formation slots for RViz / Foxglove."""

    def __init__(self):
        super().__init__(NAME)
        view = ParameterSet(self, visualizer_specs()).view
        self.frame = view['world_frame']
        self.robots = list(view['robots'])
        self.rho = np.asarray(view['formation_rho'], dtype=float)
        self.theta = np.asarray(view['formation_theta'], dtype=float)
        if self.rho.shape != (len(self.robots),) or self.theta.shape != self.rho.shape:
            raise ValueError("parameters 'formation_rho' and 'formation_theta' need one value "
                             f'per robot ({len(self.robots)})')
        if view['source'] not in ('ground_truth', 'pose'):
            raise ValueError("parameter 'source' must be ground_truth or pose")
        n = len(self.robots)
        self.poses = np.full((n, 3), np.nan)
        self.trails = [deque(maxlen=view['trail_length']) for _ in range(n)]
        self.leader = None
        self.leader_path = deque(maxlen=view['trail_length'])
        self.stamp_ns = 0
        for i, robot in enumerate(self.robots):
            if view['source'] == 'ground_truth':
                self.create_subscription(Odometry, contract.GROUND_TRUTH.of(robot),
                                         lambda m, i=i: self._on_odometry(i, m),
                                         qos.requested(contract.GROUND_TRUTH))
            else:
                self.create_subscription(PoseStamped, contract.POSE.of(robot),
                                         lambda m, i=i: self._on_pose(i, m),
                                         qos.requested(contract.POSE))
        self.create_subscription(MultiDOFJointTrajectory, contract.REFERENCE.name,
                                 self._on_reference, qos.REFERENCE_SUB)   # shows a latched one
        self.pub = self.create_publisher(MarkerArray, TOPIC, qos.MARKERS)
        self.create_timer(1.0 / view['rate'], self.publish,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _set(self, i, stamp, pose):
        self.poses[i] = pose
        self.stamp_ns = max(self.stamp_ns, stamp)
        self.trails[i].append((float(pose[0]), float(pose[1])))

    def _on_odometry(self, i, msg):
        p = msg.pose.pose
        wrapped = PoseStamped(header=msg.header)
        wrapped.pose = p
        try:
            stamp, _f, pose = msg_to_pose(wrapped)
        except ValueError:
            return
        self._set(i, stamp, pose)

    def _on_pose(self, i, msg):
        try:
            stamp, _f, pose = msg_to_pose(msg)
        except ValueError:
            return
        self._set(i, stamp, pose)

    def _on_reference(self, msg):
        try:
            stamp, _f, ref = msg_to_reference(msg)
        except ValueError:
            return
        self.leader = ref.p
        self.stamp_ns = max(self.stamp_ns, stamp)
        self.leader_path.append((float(ref.p[0]), float(ref.p[1])))

    def markers(self):
        """Return the current ``MarkerArray``."""
        stamp = ns_to_time(self.stamp_ns)
        out = MarkerArray()
        known = np.all(np.isfinite(self.poses), axis=1)
        slots = (slot_positions(self.leader, np.where(known[:, None], self.poses, 0.0),
                                self.rho, self.theta) if self.leader is not None else None)
        z = output(np.where(known[:, None], self.poses, 0.0), self.rho, self.theta)
        for i, _robot in enumerate(self.robots):
            rgb = COLORS[i % len(COLORS)]
            if not known[i]:
                continue
            arrow = _marker('robots', i, Marker.ARROW, self.frame, stamp, rgb,
                            scale=(0.6, 0.15, 0.15))
            _place(arrow, *self.poses[i])
            trail = _marker('trails', i, Marker.LINE_STRIP, self.frame, stamp, rgb, 0.6,
                            (0.04, 0.0, 0.0))
            trail.points = [Point(x=x, y=y) for x, y in self.trails[i]]
            point = _marker('outputs', i, Marker.SPHERE, self.frame, stamp, rgb,
                            scale=(0.12, 0.12, 0.12))
            _place(point, *z[i])
            out.markers += [arrow, trail, point]
            if slots is not None:
                slot = _marker('slots', i, Marker.SPHERE, self.frame, stamp, rgb, 0.35,
                               (0.3, 0.3, 0.3))
                _place(slot, *slots[i])
                out.markers.append(slot)
        if self.leader is not None:
            lead = _marker('leader', 0, Marker.ARROW, self.frame, stamp, (0.0, 0.0, 0.0),
                           scale=(0.8, 0.2, 0.2))
            _place(lead, *self.leader)
            path = _marker('leader_path', 0, Marker.LINE_STRIP, self.frame, stamp,
                           (0.0, 0.0, 0.0), 0.5, (0.05, 0.0, 0.0))
            path.points = [Point(x=x, y=y) for x, y in self.leader_path]
            out.markers += [lead, path]
        return out

    def publish(self):
        """Publish the markers (nothing before the first message)."""
        if self.stamp_ns or self.leader is not None:
            self.pub.publish(self.markers())


def main(args=None):
    """Entry point of ``formation_visualizer``."""
    main_for(FormationVisualizer, NAME)


if __name__ == '__main__':
    main()
