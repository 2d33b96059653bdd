"""
Several follower controllers in one process: one node per robot, one executor.

``follower_team ROBOT [ROBOT ...] --ros-args --params-file ...`` runs a
:class:`~wmr_formation_ros.nodes.follower_controller.FollowerController` in the
namespace ``/<ROBOT>`` for every robot named on the command line; without robot
arguments, one for every entry of the ``robots`` parameter (the ``/**`` section of
the scenario files), read by a short-lived ``follower_team`` node.  Every follower
node reads its parameters from the same files as a separate process would (its
``/<robot>/follower_controller`` section, ``-p`` overrides act on all of them) and
behaves exactly like ``follower_controller``: same topics, QoS, fail-safe and
lockstep rules.  Do not remap ``__node`` or ``__ns`` (that would rename every node),
and do not remap ``pose`` with ``-r`` (that remaps it for every node): an argument
``ROBOT:FROM=TO`` (``follower_1:pose=/vrpn_mocap/robot1/pose``; ``:=`` would be rcl's
deprecated global remap) remaps a topic of that robot's node only.

Hosting many followers in one process saves the per-process interpreter, DDS
participant and memory (BENCHMARKS.md); the followers then share one core.

**Team transport** (parameter ``team_transport: true``, simulation only; issue #21): the
process's followers do not subscribe their own ``pose`` and ``/leader/reference`` nor publish
their own ``wheel_voltages``.  One node, ``/follower_team_<first robot>``
(:class:`TeamTransport`), reads ``/team/poses`` (every robot's pose in one message, written
by the plant simulator) and the reference once for all of them, hands each follower its
entry (and its neighbours' poses) exactly as its own subscription would, and publishes the
commands the followers computed in that callback as one ``/team/wheel_voltages``.  Each
follower's supervisor, parameters, services, ``controller_state`` and ``/diagnostics`` stay
its own.  It cuts the deliveries per step from about 3 N to a few per process
(BENCHMARKS.md); the price is that ``ros2 topic echo /<robot>/wheel_voltages`` shows
nothing (echo ``/team/wheel_voltages``), and only the plant simulator writes
``/team/poses`` (real robots: the per-robot contract, docs/hardware.md).
"""

import sys
import traceback

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import JointState, MultiDOFJointState
from trajectory_msgs.msg import MultiDOFJointTrajectory

from .follower_controller import FollowerController
from ..interface import contract
from ..interface.diagnostics import ERROR
from ..interface.remaps import parse_remap
from ..ros import qos
from ..ros.conversions import team_pose_at, team_voltages_to_msg, time_to_ns
from ..ros.graph_report import QoSReports, status_array
from ..ros.runtime import FormationNode, main_for
from ..supervision.team_transport import CommandBatch

NAME = 'follower_team'


class TeamTransport(FormationNode):
    """
    The team transport of one ``follower_team`` process (see the module docstring).

    Create it, construct the followers with ``team=`` it (each registers), then call
    :meth:`start`, which subscribes and publishes for all of them.
    """

    def __init__(self, robots):
        super().__init__(f'{NAME}_{robots[0]}')
        self.followers = []
        self.ref_sub = self.pose_sub = self.pub = None
        self.batch = CommandBatch()
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.msg = JointState()   # refilled per publication
        self._names = None        # joint_names of the last /team/poses, and their indices
        self._index = {}

    def register(self, follower):
        """Deliver this follower's inputs and publish its commands (called by it)."""
        self.followers.append(follower)

    def start(self):
        """Create the team topics once every follower registered."""
        modes = {f.sup.lockstep for f in self.followers}
        if len(modes) != 1:
            raise ValueError("the followers of one team transport must agree on 'lockstep'")
        lockstep = modes.pop()
        self.diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS.name,
                                              qos.DIAGNOSTICS)
        self.qos_reports = QoSReports(self, f'{self.get_name()}: QoS', self.get_name(),
                                      self._publish_diagnostics)
        self.pub = self.create_publisher(JointState, contract.TEAM_WHEEL_VOLTAGES.name,
                                         qos.of(contract.TEAM_WHEEL_VOLTAGES))
        self.ref_sub = self.create_subscription(
            MultiDOFJointTrajectory, contract.REFERENCE.name, self._on_reference,
            **self.qos_reports.subscription_kwargs(contract.requested(contract.REFERENCE,
                                                                      lockstep)))
        self.pose_sub = self.create_subscription(
            MultiDOFJointState, contract.TEAM_POSES.name, self._on_poses,
            **self.qos_reports.subscription_kwargs(contract.requested(contract.TEAM_POSES,
                                                                      lockstep)))
        self.get_logger().info(f'team transport for {[f.robot for f in self.followers]}: '
                               f'{contract.TEAM_POSES.name} and {contract.REFERENCE.name} in, '
                               f'{contract.TEAM_WHEEL_VOLTAGES.name} out')

    def _publish_diagnostics(self):
        refused = self.qos_reports.status()
        if refused is not None:
            self.diag_pub.publish(status_array(self.get_clock().now().nanoseconds,
                                               refused.name, refused.hardware_id, ERROR,
                                               refused.message))

    def command(self, names, u, stamp_ns):
        """Take a follower's command: into the open batch, or published at once."""
        if self.batch.add(names, u, stamp_ns):
            self._send()

    def _send(self):
        names, efforts, stamp_ns = self.batch.take()
        if names:
            self.pub.publish(team_voltages_to_msg(names, efforts, stamp_ns, self.msg))

    def _deliver(self, what, work):
        """Run ``work`` with the batch open; publish what it collected; faults stop all."""
        self.batch.begin()
        try:
            work()
        except Exception as exc:   # noqa: B902 - every error must stop the wheels
            self.get_logger().error(f'{type(exc).__name__} in {what}: {exc}\n'
                                    + ''.join(traceback.format_exception(exc)).rstrip())
            for follower in self.followers:
                follower.on_fault(f'the {what} of the team transport', exc)
        finally:
            if self.batch.close():
                self._send()

    def _on_reference(self, msg):
        def work():
            for follower in self.followers:
                follower.team_inputs[0](msg)
        self._deliver('reference callback', work)

    def _indices(self, names):
        if names != self._names:
            self._names = list(names)
            self._index = {name: i for i, name in enumerate(self._names)}
        return self._index

    def _pose(self, follower, msg, i, stamp, clocks):
        try:
            pose = team_pose_at(msg, i, follower.quaternion_tolerance)
            return stamp, msg.header.frame_id, pose, None, clocks
        except ValueError as exc:
            return stamp, None, None, str(exc), clocks

    def _on_poses(self, msg):
        def work():
            # one arrival for all: the clocks are read once (a follower reads its own
            # when it gets its pose alone: the same clocks, microseconds apart)
            clocks = (self.get_clock().now().nanoseconds, self.steady.now().nanoseconds)
            stamp = time_to_ns(msg.header.stamp)
            index = self._indices(msg.joint_names)
            for follower in self.followers:   # the neighbours' poses of the step first
                for name in (follower.neighbours.names if follower.neighbours else ()):
                    if name in index:
                        follower.team_inputs[2](name, *self._pose(follower, msg, index[name],
                                                                  stamp, clocks))
            for follower in self.followers:
                i = index.get(follower.robot)
                if i is not None:   # not in this message: as a lost pose
                    follower.team_inputs[1](*self._pose(follower, msg, i, stamp, clocks))
        self._deliver('pose callback', work)


def robots_from(argv):
    """Robot names given before ``--ros-args`` (empty: use the ``robots`` parameter)."""
    return [a.strip('/') for a in remove_ros_args(args=list(argv))[1:]
            if a.strip('/') and '=' not in a]


def remaps_from(argv):
    """Per-robot remaps ``ROBOT:FROM=TO`` given before ``--ros-args``: {robot: [(from, to)]}."""
    remaps = {}
    for arg in remove_ros_args(args=list(argv))[1:]:
        if '=' in arg:
            remap = parse_remap(arg, '=')
            remaps.setdefault(remap.robot, []).append((remap.source, remap.target))
    return remaps


def team_parameters():
    """Read ``robots`` and ``team_transport`` with a temporary node: (robots, team_transport)."""
    node = Node(NAME)
    try:
        node.declare_parameter('robots', Parameter.Type.STRING_ARRAY)
        node.declare_parameter('team_transport', False)
        robots = node.get_parameter_or('robots').value   # None when not set
        team = node.get_parameter('team_transport').value
    finally:
        node.destroy_node()
    if not isinstance(team, bool):
        raise ValueError(f"parameter 'team_transport' must be true or false, not {team!r}")
    return list(robots or ()), team


def build_team(robots=None, remaps=None, team_transport=None):
    """
    Create one follower node per robot (``None``: the ``robots`` parameter).

    ``team_transport``: None reads the parameter; True adds a :class:`TeamTransport`.
    """
    shared, team = team_parameters()
    team = team if team_transport is None else bool(team_transport)
    robots = list(robots) if robots else shared
    if not robots:
        raise ValueError("no robots: name them as arguments or set parameter 'robots'")
    remaps = dict(remaps or {})
    if len(set(robots)) != len(robots):
        raise ValueError(f'robot names must be unique, got {robots}')
    strangers = sorted(set(remaps) - set(robots))
    if strangers:
        raise ValueError(f'remap for {strangers}: not hosted here ({robots})')
    if team and remaps:
        raise ValueError("per-robot remaps do not apply with 'team_transport' (the followers "
                         'read /team/poses and publish /team/wheel_voltages)')
    nodes, transport = [], None
    try:
        transport = TeamTransport(robots) if team else None
        for robot in robots:
            nodes.append(FollowerController(namespace=f'/{robot}',
                                            remaps=remaps.get(robot, ()), team=transport))
        if transport is not None:
            transport.start()
            nodes.append(transport)
    except Exception:
        for node in nodes + ([transport] if transport is not None else []):
            node.destroy_node()
        raise
    return nodes


def main(args=None):
    """Entry point of ``follower_team``."""
    robots, remaps = robots_from(sys.argv), remaps_from(sys.argv)
    main_for(lambda: build_team(robots, remaps), NAME)


if __name__ == '__main__':
    main()
