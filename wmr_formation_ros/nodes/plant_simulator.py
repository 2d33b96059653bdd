"""
Plant simulator node: the whole team's robots and pose sensor.

Runs :class:`wmr_formation_ros.core.simulation.World` (plant + seeded sensor) for
the robots named in ``robots``; initial poses come from ``initial_poses.<robot>``.
Per robot it publishes ``<robot>/pose`` (PoseStamped, measured, sensor-data QoS)
and ``<robot>/ground_truth`` (Odometry, true pose and body twist) and holds the
newest ``<robot>/wheel_voltages`` (zero-order hold; zeros until the first),
clamped to ``voltage_limit``.  With the team transport (issue #21, ``follower_team``
``team_transport``) it also publishes every measured pose of a tick in one
``/team/poses`` (MultiDOFJointState) and reads ``/team/wheel_voltages`` (JointState, two
entries ``<robot>/<joint>`` per robot) as each robot's own command; a robot's own
``pose``, the team message and ``ground_truth`` are each published only while read.
A command of the wrong length or with non-finite
values is rejected (warning once per burst) and the robot brakes (zero voltage);
in realtime mode a robot whose commands stop for ``command_timeout`` s brakes
too, as a motor driver's watchdog must (docs/hardware.md).

* ``mode: realtime``: a wall-clock timer at ``rate`` Hz integrates the plant over
  the elapsed time and publishes.
* ``mode: lockstep``: publishes ``/clock`` = ``t_k = k control_period`` and the
  poses measured for step ``k``, waits for one new voltage message per robot (at
  most ``lockstep_timeout`` s, then holds the old ones and warns), advances the
  plant by one period and goes on: the offline loop of :mod:`core.simulation`,
  across processes.  It starts once every follower and the leader are connected
  and, with ``autostart: false``, once ``~/start`` (std_srvs/Trigger) was called.
  A follower silent for ``lockstep_give_up`` s (over held steps), or a team that
  does not connect within it, ends the run (exit status 3) with one error line
  ``lockstep stalled ...`` naming the silent followers and what each lacks
  (:func:`..supervision.lockstep.silence_report`; from then on it also reads the
  followers' ``/diagnostics``).

``duration`` > 0 ends the run (exit status 0) after that much simulated time;
``record_path`` (non-empty) saves a record (:mod:`wmr_formation_ros.interface.record`)
at the end or on SIGINT/SIGTERM.  A lockstep run logs its speed at the end
(steps, wall time, simulated seconds per wall second).

``stats_path`` (non-empty, realtime mode) writes timing statistics as JSON at the
end (benchmarks/, BENCHMARKS.md): per robot the loop latency of every control
period, from just before its pose is published to the first voltage message
received from it after that (steady clock), and the **missed control periods**:
periods in which no voltage message of the robot arrived before the next pose
was published; plus the actual tick periods.  Counting starts ``stats_skip`` s
after every robot answered once (discovery is over).

:class:`RealtimePlantSimulator` and :class:`LockstepPlantSimulator` share
:class:`PlantSimulatorBase` (parameters, world, topics, pose publishing, record) and
wire only their own stepping; :func:`make_simulator` constructs the one that parameter
``mode`` names.  Their decisions (command hold, time-out and braking, the lockstep
start and give-up) are ROS-free: :mod:`..supervision.plant_supervisor`.
"""

import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState, MultiDOFJointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ..core.simulation import World
from ..core.timing import step_seconds, to_ns, to_s
from ..interface import contract
from ..interface.diagnostics import ERROR
from ..interface.record import Recorder
from ..ros import qos
from ..ros.conversions import (clock_msg, msg_to_reference, odometry_msg, pose_to_msg,
                               reference_leader_ns, team_poses_to_msg)
from ..ros.graph_report import QoSReports, status_array
from ..ros.parameters import ParameterSet, Spec
from ..ros.runtime import FormationNode, main_for
from ..ros.specs import simulator_specs
from ..supervision.lockstep import EXIT_STALLED, LockstepStepper
from ..supervision.loop_stats import LoopStats
from ..supervision.plant_supervisor import (CommandHold, Connection, LockstepStart, speed_line,
                                            stall_report, Start)
from ..supervision.team_transport import TeamCommands

NAME = 'plant_simulator'
MODES = ('realtime', 'lockstep')


class PlantSimulatorBase(FormationNode):
    """
    What both modes share: parameters, world, topics, pose publishing, the record.

    A subclass sets :attr:`MODE` and wires its own stepping; it answers each valid or
    rejected command in :meth:`_answered`.
    """

    MODE = None   # 'realtime' | 'lockstep', the subclass's value of parameter 'mode'

    def __init__(self):
        super().__init__(NAME)
        view = self._declare_parameters()
        self.hold = CommandHold(self.robots, view['voltage_limit'], view['command_timeout'])
        self.world = World(view, self.initial_poses)
        self.frame, self.duration = view['world_frame'], float(view['duration'])
        self.period_ns = to_ns(view['control_period'])
        self.record_path = view['record_path']
        self.recorder = Recorder(self.robots, self.MODE) if self.record_path else None
        self.stats = None   # real time: the LoopStats of stats_path
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._create_topics()
        self.create_timer(1.0, self._publish_diagnostics, clock=self.steady)
        self.get_logger().info(f'{self.MODE} simulation of {self.robots}')

    def _declare_parameters(self):
        """Declare and check the parameters; set ``robots``, ``initial_poses``; the view."""
        self.params = ParameterSet(self, simulator_specs())
        view = self.params.view
        if view['mode'] != self.MODE:
            raise ValueError(f"parameter 'mode' must be {self.MODE!r} for "
                             f"{type(self).__name__} (one of {MODES}), not {view['mode']!r}")
        self.robots = list(view['robots'])
        if not self.robots or len(set(self.robots)) != len(self.robots):
            raise ValueError("parameter 'robots' must be a non-empty list of unique names")
        self.params.declare({
            f'initial_poses.{r}': Spec(f'initial pose [x m, y m, phi rad] of {r}',
                                       ptype=Parameter.Type.DOUBLE_ARRAY, required=True,
                                       read_only=True)
            for r in self.robots})
        poses = []
        for r in self.robots:
            pose = np.asarray(view[f'initial_poses.{r}'], dtype=float)
            if pose.shape != (3,) or not np.all(np.isfinite(pose)):
                raise ValueError(f"parameter 'initial_poses.{r}' must be 3 finite numbers")
            poses.append(pose)
        self.initial_poses = np.array(poses)
        return view

    def _create_topics(self):
        """Per robot pose and ground-truth publishers and the command subscriptions."""
        self.pose_msgs = [pose_to_msg((0.0, 0.0, 0.0), 0, self.frame) for _ in self.robots]
        self.pose_pubs = [
            self.create_publisher(PoseStamped, f'{r}/{contract.POSE.name}', qos.POSE)
            for r in self.robots]
        self.truth_pubs = [self.create_publisher(Odometry, f'{r}/{contract.GROUND_TRUTH.name}',
                                                 qos.GROUND_TRUTH) for r in self.robots]
        # the team transport (issue #21): every pose in one message, while it is read
        self.team_pose_pub = self.create_publisher(MultiDOFJointState, contract.TEAM_POSES.name,
                                                   qos.of(contract.TEAM_POSES))
        self.team_pose_msg = team_poses_to_msg(self.initial_poses, 0, self.frame, self.robots)
        self.team_commands = TeamCommands(self.robots)
        # best effort + volatile in real time (every publisher matches); lockstep needs
        # reliable commands (contract.requested) and reports the publishers it refuses
        self.diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS.name,
                                              qos.DIAGNOSTICS)
        self.qos_reports = QoSReports(self, f'{NAME}: QoS', NAME, self._publish_diagnostics)
        lockstep = self.MODE == 'lockstep'
        commands = contract.requested(contract.WHEEL_VOLTAGES, lockstep)
        self.voltage_subs = [
            self.create_subscription(
                Float64MultiArray, f'{r}/{contract.WHEEL_VOLTAGES.name}',
                lambda msg, i=i: self._on_voltage_msg(i, msg),
                **self.qos_reports.subscription_kwargs(commands,
                                                       f'{r}/{contract.WHEEL_VOLTAGES.name}'))
            for i, r in enumerate(self.robots)]
        team = contract.TEAM_WHEEL_VOLTAGES.name
        self.team_voltage_sub = self.create_subscription(
            JointState, team, self._on_team_voltages,
            **self.qos_reports.subscription_kwargs(
                contract.requested(contract.TEAM_WHEEL_VOLTAGES, lockstep), team))
        if self.recorder is not None:
            self.create_subscription(
                MultiDOFJointTrajectory, contract.REFERENCE.name, self._on_reference,
                **self.qos_reports.subscription_kwargs(contract.requested(contract.REFERENCE,
                                                                          lockstep)))

    def _publish_diagnostics(self):
        """Publish the QoS refusals on ``/diagnostics`` (the simulator reports nothing else)."""
        refused = self.qos_reports.status()
        if refused is not None:
            msg = status_array(self.get_clock().now().nanoseconds, refused.name,
                               refused.hardware_id, ERROR, refused.message)
            self.diag_pub.publish(msg)

    # -- inputs -------------------------------------------------------------
    def _command_ns(self):
        """Node clock a command's time-out runs from (None: no time-out)."""
        return None

    def _on_voltage_msg(self, i, msg):
        self._on_voltages(i, msg.data)

    def _on_voltages(self, i, data):
        reason = self.hold.command(i, data, self._command_ns())
        if reason is not None:
            warning = self.hold.rejection_warning(i, reason, self.steady.now().nanoseconds)
            if warning is not None:
                self.get_logger().warning(warning)
        self._answered(i, reason is None)

    def _on_team_voltages(self, msg):
        """``/team/wheel_voltages``: each entry is its robot's command, as on its own topic."""
        commands, problems = self.team_commands.parse(msg.name, msg.effort)
        if problems:
            warning = self.hold.team_warning('; '.join(problems), self.steady.now().nanoseconds)
            if warning is not None:
                self.get_logger().warning(warning)
        for i, data in commands:
            self._on_voltages(i, data)

    def _answered(self, i, accepted):
        """Robot ``i`` sent a command (``accepted``: valid, now held); the mode's reaction."""

    def _on_reference(self, msg):
        try:
            stamp, _frame, ref = msg_to_reference(msg)
        except ValueError:
            return
        self.recorder.add_reference(stamp, ref, reference_leader_ns(msg))   # its leader time

    # -- publishing ---------------------------------------------------------
    def _pose_msg(self, i, pose, stamp_ns):
        """
        Return robot ``i``'s own ``PoseStamped``, set to ``pose`` at ``stamp_ns``.

        :func:`..ros.conversions.pose_to_msg` without building a message per pose
        (``publish`` serializes at once, so the message is reused; issue #21).
        """
        msg = self.pose_msgs[i]
        stamp = msg.header.stamp
        stamp.sec, stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        position, orientation = msg.pose.position, msg.pose.orientation
        position.x, position.y = float(pose[0]), float(pose[1])
        half = 0.5 * float(pose[2])   # yaw about z: (0, 0, sin, cos) of the half angle
        orientation.z, orientation.w = math.sin(half), math.cos(half)
        return msg

    def _publish_poses(self, measured, stamp_ns):
        """
        Publish the measured poses where they are read: each robot's ``pose``, ``/team/poses``.

        The loop statistics start each robot's period just before its pose leaves: the
        team message when it is read, else the robot's own (a pose nobody reads starts
        one too: that period cannot be answered).
        """
        stats = self.stats
        team = self.team_pose_pub.get_subscription_count() > 0
        if team:
            for i in range(len(self.robots)) if stats is not None else ():
                stats.published(i)
            self.team_pose_pub.publish(team_poses_to_msg(measured, stamp_ns, self.frame,
                                                         self.robots, self.team_pose_msg))
        for i, pub in enumerate(self.pose_pubs):
            if stats is not None and not team:
                stats.published(i)
            if pub.get_subscription_count():
                pub.publish(self._pose_msg(i, measured[i], stamp_ns))

    def _publish(self, stamp_ns):
        """Measure and publish every robot's pose and ground truth; return measured."""
        measured = self.world.measure()
        p, v = self.world.plant.p, self.world.plant.v
        self._publish_poses(measured, stamp_ns)
        for i, robot in enumerate(self.robots):
            if self.truth_pubs[i].get_subscription_count():   # skip the work if unread
                self.truth_pubs[i].publish(odometry_msg(p[i], v[i], stamp_ns, self.frame,
                                                        f'{robot}/base_link'))
        return measured

    def on_exit(self):
        """Write the record, if asked for."""
        if self.recorder is not None:
            self.recorder.save(self.record_path)
            self.get_logger().info(f'record of {len(self.recorder.rows)} steps written to '
                                   f'{self.record_path}')


class RealtimePlantSimulator(PlantSimulatorBase):
    """``mode: realtime``: a wall-clock timer integrates the plant over the elapsed time."""

    MODE = 'realtime'

    def __init__(self):
        super().__init__()
        view = self.params.view
        self.stats = LoopStats(len(self.robots), view['stats_skip']) \
            if view['stats_path'] else None
        self.t0_ns = self.last_ns = None   # node clock of the first and the previous tick
        self.create_timer(1.0 / view['rate'], self._on_tick)

    def _command_ns(self):
        return self.get_clock().now().nanoseconds

    def _answered(self, i, accepted):
        if accepted and self.stats is not None:
            self.stats.answer(i)

    def _on_tick(self):
        if self.stats is not None:
            self.stats.tick()
        now = self.get_clock().now().nanoseconds
        for warning in self.hold.expire(now):
            self.get_logger().warning(warning)
        if self.t0_ns is None:
            self.t0_ns = self.last_ns = now
        else:
            dt = step_seconds(now, self.last_ns)
            p, v = self.world.plant.p.copy(), self.world.plant.v.copy()
            applied = self.world.advance(self.hold.u, dt)
            if self.recorder is not None:
                self.recorder.add(to_s(self.last_ns - self.t0_ns), self.last_ns, p, v,
                                  self.measured, applied)
            self.last_ns = now
        if self.duration > 0.0 and step_seconds(now, self.t0_ns) >= self.duration:
            self.get_logger().info(f'duration {self.duration} s reached')
            self.finish(0)
            return
        self.measured = self._publish(now)

    def on_exit(self):
        """Write the statistics and the record, if asked for."""
        if self.stats is not None:
            self.stats.save(self.params.view['stats_path'], self.robots)
        super().on_exit()


class LockstepPlantSimulator(PlantSimulatorBase):
    """``mode: lockstep``: ``/clock`` and the poses of step ``k``, then the voltages."""

    MODE = 'lockstep'

    def __init__(self):
        super().__init__()
        view = self.params.view
        # load the plant kernel now, not in step 0 (a throwaway world)
        World(view, self.initial_poses).advance(np.zeros((len(self.robots), 2)),
                                                view['control_period'])
        self.stepper = LockstepStepper(len(self.robots), self.period_ns,
                                       int(round(self.duration * 1e9 / self.period_ns)),
                                       to_ns(view['lockstep_timeout']),
                                       give_up_ns=to_ns(view['lockstep_give_up']))
        self.start = LockstepStart(self.stepper, view['autostart'])
        self.wall_start = None    # perf_counter at step 0
        self.diag_values = {}     # robot: key values of its last /diagnostics status
        self.diag_sub = None      # subscribed only once a step is late (no cost before)
        self.clock_pub = self.create_publisher(ClockMsg, contract.CLOCK.name, qos.CLOCK_PUB)
        self.create_service(Trigger, '~/start', self._on_start)
        self.create_timer(0.02, self._watch, clock=self.steady)

    def _answered(self, i, accepted):
        if self.stepper.answered(i):   # a rejected command answers too (the robot brakes)
            self._advance()

    def _connection(self):
        """Return what the simulator sees of its team in the graph now."""
        team = self._team_connected()
        return Connection(tuple(p.get_subscription_count() > 0 or t
                                for p, t in zip(self.pose_pubs, team)),
                          tuple(s.get_publisher_count() > 0 or t
                                for s, t in zip(self.voltage_subs, team)),
                          self.clock_pub.get_subscription_count() > 0
                          and self.count_publishers(contract.REFERENCE.name) > 0)

    def _team_connected(self):
        """
        Return, per robot, whether the team transport serves it.

        That is: a node in its namespace, a ``/team/poses`` reader and a
        ``/team/wheel_voltages`` writer in the graph.

        The graph does not say which process reads for which robot; a process that
        matched later gets the step's poses again (the re-send of a late step).
        """
        if not (self.team_pose_pub.get_subscription_count()
                and self.team_voltage_sub.get_publisher_count()):
            return (False,) * len(self.robots)
        namespaces = {ns.strip('/') for _name, ns in self.get_node_names_and_namespaces()}
        return tuple(r in namespaces for r in self.robots)

    def _on_start(self, _request, response):
        """``~/start``: allow the lockstep run to take step 0 once the team is connected."""
        response.success = True   # idempotent, as the leader's: a caller may repeat it
        response.message = self.start.request()
        return response

    def _on_diagnostics(self, msg):
        """Keep each follower's last /diagnostics key values (read once a step is late)."""
        for status in msg.status:
            if status.hardware_id in self.robot_index:
                self.diag_values[status.hardware_id] = {kv.key: kv.value
                                                        for kv in status.values}

    def _listen_to_diagnostics(self):
        if self.diag_sub is None:
            self.robot_index = {r: i for i, r in enumerate(self.robots)}
            self.diag_sub = self.create_subscription(DiagnosticArray, contract.DIAGNOSTICS.name,
                                                     self._on_diagnostics, qos.DIAGNOSTICS)

    def _give_up(self, silent, connection=None, starting=False):
        """End the lockstep run: one error line naming the silent followers, exit 3."""
        self.get_logger().error(stall_report(self.robots, silent,
                                             connection or self._connection(),
                                             self.diag_values, self.stepper, starting))
        self._log_speed()
        self.finish(EXIT_STALLED)

    def _watch(self):
        now = self.steady.now().nanoseconds
        if not self.start.started:
            self._before_start(now)
            return
        tick = self.stepper.tick(now)
        if tick.give_up:
            self._give_up(tick.give_up)
            return
        # the same measurements again (a lost best-effort pose): every robot's, since a
        # filtering follower also waits for its neighbours' poses of the step (issue #22;
        # a follower that answered ignores the repeat)
        if tick.resend:
            self._publish_poses(self.measured, self.stepper.stamp_ns)
        if tick.timed_out:
            self._listen_to_diagnostics()
            missing = [self.robots[i] for i in tick.timed_out]
            self.get_logger().warning(f'step {self.stepper.k}: no voltages from {missing} '
                                      f"within {self.params.view['lockstep_timeout']} s; "
                                      'holding')
            self._advance()

    def _before_start(self, now):
        """Take step 0 once asked to and connected; give up on a team that never connects."""
        decision = self.start.check(now, self._connection)
        if decision is Start.GO:
            self.get_logger().info('all followers connected, starting lockstep')
            self.wall_start = time.perf_counter()
            self._publish_step()
        elif decision is not Start.WAIT:
            self._listen_to_diagnostics()
            if decision is Start.GIVE_UP:
                connection = self._connection()
                self._give_up(connection.unconnected(), connection, starting=True)

    def _publish_step(self):
        stamp = self.stepper.begin(self.steady.now().nanoseconds)
        self.clock_pub.publish(clock_msg(stamp))
        self.p_before = self.world.plant.p.copy()
        self.v_before = self.world.plant.v.copy()
        self.measured = self._publish(stamp)

    def _advance(self):
        applied = self.world.advance(self.hold.u, self.period_ns * 1e-9)
        stamp = self.stepper.stamp_ns
        if self.recorder is not None:
            self.recorder.add(to_s(stamp), stamp, self.p_before, self.v_before, self.measured,
                              applied)
        if self.stepper.advance():
            self.get_logger().info(f'duration {self.duration} s reached')
            self._log_speed()
            self.finish(0)
            return
        self._publish_step()

    def _log_speed(self):
        """Log the lockstep speed (steps, wall time, simulated s per wall s)."""
        wall = None if self.wall_start is None else time.perf_counter() - self.wall_start
        line = speed_line(self.stepper.k, self.period_ns, wall)
        if line is not None:
            self.get_logger().info(line)


SIMULATORS = {RealtimePlantSimulator.MODE: RealtimePlantSimulator,
              LockstepPlantSimulator.MODE: LockstepPlantSimulator}


def read_mode():
    """
    Return parameter ``mode`` as this process's simulator node reads it.

    A short-lived node of the same name (no parameter or type-description services, no
    rosout) declares it alone, so that the process's ``--params-file``, ``-p`` and remaps
    apply to it as to the simulator; it is destroyed before the simulator is constructed.
    """
    node = Node(NAME, start_parameter_services=False, enable_rosout=False,
                parameter_overrides=[Parameter('start_type_description_service', value=False)])
    try:
        return ParameterSet(node, {'mode': simulator_specs()['mode']}).view['mode']
    finally:
        node.destroy_node()


def make_simulator():
    """Construct the simulator of parameter ``mode`` (realtime | lockstep)."""
    mode = read_mode()
    if mode not in SIMULATORS:
        raise ValueError(f"parameter 'mode' must be one of {MODES}, not {mode!r}")
    return SIMULATORS[mode]()


def main(args=None):
    """Entry point of ``plant_simulator``."""
    main_for(make_simulator, NAME)


if __name__ == '__main__':
    main()
