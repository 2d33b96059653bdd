"""
Plant simulator node: the whole team's robots and pose sensor.

Runs :class:`wmr_formation_ros.core.simulation.World` (plant + seeded sensor) for
the robots named in ``robots``; initial poses come from ``initial_poses.<robot>``.
Per robot it publishes ``<robot>/pose`` (PoseStamped, measured, sensor-data QoS)
and ``<robot>/ground_truth`` (Odometry, true pose and body twist) and holds the
newest ``<robot>/wheel_voltages`` (zero-order hold; zeros until the first),
clamped to ``voltage_limit``.  A command of the wrong length or with non-finite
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
"""

import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ..core.simulation import World
from ..core.timing import step_seconds, to_ns, to_s
from ..interface import contract
from ..interface.diagnostics import ERROR
from ..interface.record import Recorder
from ..ros import qos
from ..ros.conversions import (clock_msg, msg_to_reference, msg_to_voltages, odometry_msg,
                               pose_to_msg, reference_leader_ns)
from ..ros.graph_report import QoSReports, status_array
from ..ros.parameters import ParameterSet, Spec
from ..ros.runtime import FormationNode, main_for
from ..ros.specs import simulator_specs
from ..supervision.lockstep import (Evidence, EXIT_STALLED, LockstepStepper,
                                    silence_report)
from ..supervision.loop_stats import LoopStats
from ..supervision.validation import BurstLog, clamp_voltages

NAME = 'plant_simulator'
MODES = ('realtime', 'lockstep')
D, S = Parameter.Type.DOUBLE, Parameter.Type.STRING


class PlantSimulator(FormationNode):
    """Simulates the team and bridges it to the pose/voltage topics."""

    def __init__(self):
        super().__init__(NAME)
        self.params = ParameterSet(self, simulator_specs())
        view = self.params.view
        if view['mode'] not in MODES:
            raise ValueError(f"parameter 'mode' must be one of {MODES}, not {view['mode']!r}")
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
        if not view['command_timeout'] > 0.0:
            raise ValueError("parameter 'command_timeout' must be positive, "
                             f"got {view['command_timeout']}")
        self.world = World(view, np.array(poses))
        if view['mode'] == 'lockstep':   # load the plant kernel now, not in step 0 (throwaway)
            World(view, np.array(poses)).advance(np.zeros((len(poses), 2)),
                                                 view['control_period'])
        self.limit = float(view['voltage_limit'])
        self.command_timeout_ns = to_ns(view['command_timeout'])
        self.frame = view['world_frame']
        self.mode = view['mode']
        self.period_ns = to_ns(view['control_period'])
        self.duration = float(view['duration'])
        self.record_path = view['record_path']
        self.recorder = Recorder(self.robots, self.mode) if self.record_path else None
        n = len(self.robots)
        self.u_hold = np.zeros((n, 2))
        self.last_command_ns = [None] * n     # node clock of each robot's last valid command
        self.logs = [BurstLog(1.0) for _ in range(n)]
        self.braking = [False] * n
        self.pose_msgs = [pose_to_msg((0.0, 0.0, 0.0), 0, self.frame) for _ in self.robots]
        self.pose_pubs = [
            self.create_publisher(PoseStamped, f'{r}/{contract.POSE.name}', qos.POSE)
            for r in self.robots]
        self.truth_pubs = [self.create_publisher(Odometry, f'{r}/{contract.GROUND_TRUTH.name}',
                                                 qos.GROUND_TRUTH) for r in self.robots]
        # best effort + volatile in real time (every publisher matches); lockstep needs
        # reliable commands (contract.requested) and reports the publishers it refuses
        self.diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS.name,
                                              qos.DIAGNOSTICS)
        self.qos_reports = QoSReports(self, f'{NAME}: QoS', NAME, self._publish_diagnostics)
        lockstep = view['mode'] == 'lockstep'
        commands = contract.requested(contract.WHEEL_VOLTAGES, lockstep)
        self.voltage_subs = [
            self.create_subscription(
                Float64MultiArray, f'{r}/{contract.WHEEL_VOLTAGES.name}',
                lambda msg, i=i: self._on_voltages(i, msg),
                **self.qos_reports.subscription_kwargs(commands,
                                                       f'{r}/{contract.WHEEL_VOLTAGES.name}'))
            for i, r in enumerate(self.robots)]
        if self.recorder is not None:
            self.create_subscription(
                MultiDOFJointTrajectory, contract.REFERENCE.name, self._on_reference,
                **self.qos_reports.subscription_kwargs(contract.requested(contract.REFERENCE,
                                                                          lockstep)))
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.stats = LoopStats(n, view['stats_skip']) \
            if view['stats_path'] and self.mode == 'realtime' else None
        self.wall_start = None
        self.stepper = None
        if self.mode == 'lockstep':
            self.stepper = LockstepStepper(n, self.period_ns,
                                           int(round(self.duration * 1e9 / self.period_ns)),
                                           to_ns(view['lockstep_timeout']),
                                           give_up_ns=to_ns(view['lockstep_give_up']))
            self.diag_values = {}     # robot: key values of its last /diagnostics status
            self.diag_sub = None      # subscribed only once a step is late (no cost before)
            self.clock_pub = self.create_publisher(ClockMsg, contract.CLOCK.name, qos.CLOCK_PUB)
            self.started = False
            self.start_requested = bool(self.params.view['autostart'])
            self.create_service(Trigger, '~/start', self._on_start)
            self.create_timer(0.02, self._watch, clock=self.steady)
        else:
            self.t0_ns = None
            self.last_ns = None
            self.create_timer(1.0 / view['rate'], self._on_realtime_tick)
        self.create_timer(1.0, self._publish_diagnostics, clock=self.steady)
        self.get_logger().info(f'{self.mode} simulation of {self.robots}')

    def _publish_diagnostics(self):
        """Publish the QoS refusals on ``/diagnostics`` (the simulator reports nothing else)."""
        refused = self.qos_reports.status()
        if refused is not None:
            msg = status_array(self.get_clock().now().nanoseconds, refused.name,
                               refused.hardware_id, ERROR, refused.message)
            self.diag_pub.publish(msg)

    # -- inputs -------------------------------------------------------------
    def _on_voltages(self, i, msg):
        try:
            self.u_hold[i] = clamp_voltages(msg_to_voltages(msg), self.limit)
            if self.stepper is None:   # the command time-out of real time (not lockstep)
                self.last_command_ns[i] = self.get_clock().now().nanoseconds
            self.braking[i] = False
            self.logs[i].accept()
            if self.stats is not None:
                self.stats.answer(i)
        except ValueError as exc:
            if self.logs[i].reject(self.steady.now().nanoseconds):
                self.get_logger().warning(f'{self.robots[i]}: {exc}; braking (zero voltages)')
            self.u_hold[i] = 0.0
        if self.stepper is not None and self.stepper.answered(i):
            self._advance_lockstep()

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

    def _publish(self, stamp_ns):
        """Measure and publish every robot's pose and ground truth; return measured."""
        measured = self.world.measure()
        p, v = self.world.plant.p, self.world.plant.v
        stats = self.stats
        for i, robot in enumerate(self.robots):
            if stats is not None:
                stats.published(i)
            self.pose_pubs[i].publish(self._pose_msg(i, measured[i], stamp_ns))
            if self.truth_pubs[i].get_subscription_count():   # skip the work if unread
                self.truth_pubs[i].publish(odometry_msg(p[i], v[i], stamp_ns, self.frame,
                                                        f'{robot}/base_link'))
        return measured

    # -- lockstep -----------------------------------------------------------
    def _connected(self):
        """Return whether every follower, a /clock listener and the leader are matched."""
        return (all(p.get_subscription_count() > 0 for p in self.pose_pubs)
                and all(s.get_publisher_count() > 0 for s in self.voltage_subs)
                and self.clock_pub.get_subscription_count() > 0
                and self.count_publishers(contract.REFERENCE.name) > 0)

    def _on_start(self, _request, response):
        """``~/start``: allow the lockstep run to take step 0 once the team is connected."""
        response.success = True   # idempotent, as the leader's: a caller may repeat it
        response.message = 'already running' if self.started else 'starting when connected'
        self.start_requested = True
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

    def _leader_connected(self):
        return (self.clock_pub.get_subscription_count() > 0
                and self.count_publishers(contract.REFERENCE.name) > 0)

    def _give_up(self, silent, starting=False):
        """End the lockstep run: one error line naming the silent followers, exit 3."""
        evidence = [Evidence(self.pose_pubs[i].get_subscription_count() > 0,
                             self.voltage_subs[i].get_publisher_count() > 0,
                             self.diag_values.get(r)) for i, r in enumerate(self.robots)]
        self.get_logger().error(silence_report(
            self.robots, silent, evidence, self.stepper.k, self.stepper.stamp_ns,
            self.stepper.give_up_ns, self._leader_connected(), starting))
        self._log_speed()
        self.finish(EXIT_STALLED)

    def _watch(self):
        now = self.steady.now().nanoseconds
        if not self.started:
            if self.start_requested and self._connected():
                self.started = True
                self.get_logger().info('all followers connected, starting lockstep')
                self.wall_start = time.perf_counter()
                self._publish_step()
            elif self.start_requested:
                self._listen_to_diagnostics()
                if self.stepper.connecting(now):
                    leader = self._leader_connected()
                    self._give_up([i for i in range(len(self.robots))
                                   if not leader
                                   or not self.pose_pubs[i].get_subscription_count()
                                   or not self.voltage_subs[i].get_publisher_count()],
                                  starting=True)
            return
        tick = self.stepper.tick(now)
        if tick.give_up:
            self._give_up(tick.give_up)
            return
        # the same measurements again (a lost best-effort pose): every robot's, since a
        # filtering follower also waits for its neighbours' poses of the step (issue #22;
        # a follower that answered ignores the repeat)
        for i in (range(len(self.pose_pubs)) if tick.resend else ()):
            self.pose_pubs[i].publish(pose_to_msg(self.measured[i], self.stepper.stamp_ns,
                                                  self.frame))
        if tick.timed_out:
            self._listen_to_diagnostics()
            missing = [self.robots[i] for i in tick.timed_out]
            self.get_logger().warning(f'step {self.stepper.k}: no voltages from {missing} '
                                      f"within {self.params.view['lockstep_timeout']} s; "
                                      'holding')
            self._advance_lockstep()

    def _publish_step(self):
        stamp = self.stepper.begin(self.steady.now().nanoseconds)
        self.clock_pub.publish(clock_msg(stamp))
        self.p_before = self.world.plant.p.copy()
        self.v_before = self.world.plant.v.copy()
        self.measured = self._publish(stamp)

    def _advance_lockstep(self):
        applied = self.world.advance(self.u_hold, self.period_ns * 1e-9)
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

    # -- real time ----------------------------------------------------------
    def _command_watchdog(self, now):
        """Brake every robot whose last command is older than ``command_timeout``."""
        for i, last in enumerate(self.last_command_ns):
            if last is not None and now - last > self.command_timeout_ns \
                    and not self.braking[i]:
                self.braking[i] = True
                self.u_hold[i] = 0.0
                self.get_logger().warning(
                    f'{self.robots[i]}: no voltage command for {to_s(now - last):.3f} s '
                    f"(command_timeout {self.params.view['command_timeout']} s); braking")

    def _log_speed(self):
        """Log the lockstep speed (steps, wall time, simulated s per wall s)."""
        k = self.stepper.k
        if self.wall_start is None or not k:
            return
        wall = time.perf_counter() - self.wall_start
        sim = k * self.period_ns * 1e-9
        self.get_logger().info(
            f'lockstep speed: {k} steps ({sim:.2f} s simulated) in {wall:.3f} s wall, '
            f'{wall / k * 1e3:.3f} ms per step, {sim / wall:.2f} x real time')

    def _on_realtime_tick(self):
        if self.stats is not None:
            self.stats.tick()
        now = self.get_clock().now().nanoseconds
        self._command_watchdog(now)
        if self.t0_ns is None:
            self.t0_ns = self.last_ns = now
        else:
            dt = step_seconds(now, self.last_ns)
            p, v = self.world.plant.p.copy(), self.world.plant.v.copy()
            applied = self.world.advance(self.u_hold, dt)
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
        """Write the record and the statistics, if asked for."""
        if self.stats is not None:
            self.stats.save(self.params.view['stats_path'], self.robots)
        if self.recorder is not None:
            self.recorder.save(self.record_path)
            self.get_logger().info(f'record of {len(self.recorder.rows)} steps written to '
                                   f'{self.record_path}')


def main(args=None):
    """Entry point of ``plant_simulator``."""
    main_for(PlantSimulator, NAME)


if __name__ == '__main__':
    main()
