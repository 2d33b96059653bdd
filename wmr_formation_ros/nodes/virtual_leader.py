"""
Virtual leader node: publishes the leader reference ``/leader/reference``.

The trajectory is :func:`wmr_formation_ros.core.leader.build_leader` of the node's
``leader.*`` (+ ``robot.*``, ``plant.dt``, ``plant.integrator``) parameters.

* Real time: a timer at ``rate`` Hz publishes ``reference(t)`` stamped with the
  node clock, ``t`` = time since ``~/start`` excluding paused time.  Before the
  start, while paused and after ``~/reset`` (which rewinds to ``t = 0`` and
  pauses) the reference holds still: its velocity and acceleration are zero.
* Lockstep (``lockstep: true``, requires ``use_sim_time: true``): on the ``/clock``
  tick ``t_k`` the leader publishes ``reference(t_{k+1})`` stamped ``t_{k+1}``
  (``t_{k+1} = t_k + control_period``; the first tick also ``reference(t_k)``),
  evaluated at its stamp exactly as the offline loop of :mod:`core.simulation`.
  Publishing one period ahead takes the leader off the critical path of a
  step: a follower already holds ``reference(t_{k+1})`` when pose ``k+1``
  arrives (it waits for a reference stamped at or after the pose).

Every reference carries the leader's own time ``t`` (as above; lockstep: its stamp) in
its point's ``time_from_start``: the followers' scheduled formation changes
(``formation.changes.time``, issue #22) run on it.

Team start (real time, ``autostart`` and ``wait_for_team``, the defaults): the leader
holds its initial reference until every follower named in ``robots`` reports on
``/diagnostics`` that it controls (state ``running`` or ``saturating``: it has poses
and the reference, :mod:`wmr_formation_ros.supervision.ready`), then starts, so the whole team
sees the same first moving reference.  After ``ready_timeout`` an error names the
followers still missing; the leader keeps holding (they may still come, or
``~/start`` starts it by hand).  The leader's own status is on ``/diagnostics``
(name ``virtual_leader``, about 1 Hz and on every change: ``holding`` /
``running`` / ``paused``, ERROR after the time-out).

Team safety (real time, issue #19): the leader subscribes the team stop latch
``/team/estop`` (std_msgs/Bool, reliable + transient local): ``true`` pauses it (the
reference holds still) and ``~/start`` is refused until the latch is released
(``false``); a release starts nothing.  With ``pause_on_follower_stop`` (default) it
also pauses when a follower of its team that was controlling reports ``failsafe``,
``disarmed`` or ``fault`` on ``/diagnostics`` (:class:`~..supervision.ready.TeamWatch`), and goes
on only when ``~/start`` is called: a leader that drives on while one robot stands
still leads the others into it.
"""

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Bool
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ..core.leader import build_leader, Reference
from ..core.timing import to_ns, to_s
from ..interface import contract
from ..interface.diagnostics import DIAGNOSTICS_TOPIC, ERROR, OK, WARN
from ..ros import qos
from ..ros.conversions import reference_to_msg, time_to_ns
from ..ros.graph_report import QoSReports, status_array
from ..ros.parameters import ParameterSet
from ..ros.runtime import FormationNode, main_for
from ..ros.specs import LEADER_KEYS, leader_specs, team_specs, type_specs  # noqa: F401
from ..supervision.leader_clock import LeaderClock
from ..supervision.ready import Readiness, TeamReadiness, TeamWatch

NAME = 'virtual_leader'
DIAGNOSTICS_PERIOD_S = 1.0
D, DA, S = Parameter.Type.DOUBLE, Parameter.Type.DOUBLE_ARRAY, Parameter.Type.STRING


def held(ref):
    """Return the reference standing still where it is (paused leader)."""
    return Reference(ref.t, ref.p, np.zeros(3), np.zeros(3))


class VirtualLeader(FormationNode):
    """Publishes the virtual leader's reference trajectory."""

    def __init__(self):
        super().__init__(NAME)
        self.params = ParameterSet(self, leader_specs())
        self.params.declare(type_specs(self.params.view['leader.type']))
        view = self.params.view
        self.world_frame = view['world_frame']
        self.lockstep = bool(view['lockstep'])
        self.leader = build_leader(view)
        # load the plant kernel of an open-loop leader now (throwaway), not in the first
        # step of a lockstep run or when a waiting team starts (a 1 s stall, measured)
        build_leader(view).reference(2.0 * view['control_period'])
        self.reference_msg = None   # refilled per reference once built (issue #21)
        self.pub = self.create_publisher(MultiDOFJointTrajectory, contract.REFERENCE.name,
                                         qos.REFERENCE_PUB)
        self.clock = LeaderClock(self.lockstep, to_ns(view['control_period']))
        for service, callback in (('~/start', self._start), ('~/pause', self._pause),
                                  ('~/reset', self._reset)):
            self.create_service(Trigger, service, callback)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.team = None              # TeamReadiness while an autostart waits for the team
        self.watch = None             # TeamWatch: pause when a controlling follower stops
        self.team_stopped = False     # /team/estop is true
        self.timeout_reported = False
        self.status = (OK, 'running' if self.lockstep else 'paused', '')
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                              qos.DIAGNOSTICS)
        self.qos_reports = QoSReports(self, f'{NAME}: QoS', 'leader', self._publish_diagnostics)
        if self.lockstep:
            if not self.get_parameter('use_sim_time').value:
                raise ValueError("parameter 'lockstep' requires use_sim_time:=true")
            self._drop_time_source_subscription()
            self.create_subscription(
                ClockMsg, contract.CLOCK.name, self._on_clock,
                **self.qos_reports.subscription_kwargs(contract.requested(contract.CLOCK, True)))
        else:
            waits = view['autostart'] and view['wait_for_team']
            robots = self.params.declare(team_specs(required=waits))['robots']
            if waits:
                self.team = TeamReadiness(robots, to_ns(view['ready_timeout']), self._now())
                self._set_status(OK, 'holding', f'waiting for {self.team.describe()}')
            self.watch = TeamWatch(robots) if view['pause_on_follower_stop'] else None
            if waits or self.watch is not None:
                self.diag_sub = self.create_subscription(
                    DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics,
                    qos.requested(contract.DIAGNOSTICS))
            self.create_subscription(
                Bool, contract.TEAM_ESTOP.name, self._on_team_stop,
                **self.qos_reports.subscription_kwargs(contract.requested(contract.TEAM_ESTOP)))
            if view['autostart'] and not waits:
                self._begin()
            self.create_timer(1.0 / view['rate'], self._on_timer)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics, clock=self.steady)
        self.get_logger().info(
            f"leader {view['leader.type']}, lockstep={self.lockstep}, "
            f'running={self.clock.running}'
            + (f', holding until {self.team.robots} report ready (ready_timeout '
               f"{view['ready_timeout']} s)" if self.team is not None else ''))

    def _now(self):
        return self.get_clock().now().nanoseconds

    def _drop_time_source_subscription(self):
        """
        Let the lockstep ``/clock`` subscription also drive the node clock.

        With ``use_sim_time`` rclpy's time source subscribes ``/clock`` itself: a
        second delivery and callback of every tick.  The leader's own (reliable,
        latched) subscription sets the clock instead (:meth:`_on_clock`).
        """
        for sub in list(self.subscriptions):
            if sub.topic_name == contract.CLOCK.name:
                self.destroy_subscription(sub)

    # -- team start ---------------------------------------------------------
    def _on_diagnostics(self, msg):
        for status in msg.status:
            state = next((kv.value for kv in status.values if kv.key == 'state'), None)
            if self.team is not None:
                self.team.observe(status.name, state)
            if self.watch is not None:
                reason = self.watch.observe(status.name, state, status.message)
                if reason is not None and self.clock.running:
                    self._hold(f'{reason}; call ~/start to go on')

    def _on_team_stop(self, msg):
        stopped = bool(msg.data)
        if stopped and not self.team_stopped:
            self.get_logger().warning('team stop (/team/estop): paused')
        elif not stopped and self.team_stopped:
            self.get_logger().info('team stop released (/team/estop false): call ~/start')
        self.team_stopped = stopped
        if stopped:
            self.team = None   # no autostart after a stop either
            self._hold('team stop (/team/estop)', log=False)

    def _hold(self, reason, log=True):
        """Pause (the reference holds still) with ``reason`` on /diagnostics."""
        if self.clock.pause(self._now()) and log:
            self.get_logger().warning(f'paused: {reason}')
        self._set_status(WARN, 'paused', reason)

    def _check_team(self, now):
        """Start once every follower is ready; report a time-out once."""
        decision = self.team.decide(now)
        if decision is Readiness.READY:
            waited = to_s(now - self.team.start_ns)
            self._begin(now)
            self.get_logger().info(f'every follower is ready after {waited:.2f} s: starting')
        elif decision is Readiness.TIMED_OUT and not self.timeout_reported:
            self.timeout_reported = True
            text = (f'followers not ready after ready_timeout '
                    f'({to_s(self.team.timeout_ns):g} s): {self.team.describe()}; holding '
                    'the initial reference (call ~/start to start anyway)')
            self.get_logger().error(text)
            self._set_status(ERROR, 'holding', text)
        elif decision is Readiness.WAITING and self.status[2] != \
                f'waiting for {self.team.describe()}':
            self._set_status(OK, 'holding', f'waiting for {self.team.describe()}')

    def _begin(self, now=None):
        self.clock.start(self._now() if now is None else now)
        self.team = None
        if self.watch is not None:
            self.watch.restart()
        self._set_status(OK, 'running', '')

    def _set_status(self, level, state, detail):
        changed = (level, state, detail) != self.status
        self.status = (level, state, detail)
        if changed:
            self._publish_diagnostics()

    def _publish_diagnostics(self):
        level, state, detail = self.status
        missing = self.team.missing if self.team is not None else []
        msg = status_array(
            self._now(), NAME, 'leader', level, f'{state}: {detail}' if detail else state,
            (('state', state), ('leader_time', f'{to_s(self.clock.time(self._now())):.3f}'),
             ('missing', ' '.join(missing))))
        refused = self.qos_reports.status()
        if refused is not None:
            msg.status.append(refused)
        self.diag_pub.publish(msg)

    def _on_timer(self):
        now = self._now()
        if self.team is not None:
            self._check_team(now)
        leader_ns = self.clock.time(now)
        ref = self.leader.reference(to_s(leader_ns))
        if not self.clock.running:
            ref = held(ref)
        self.reference_msg = reference_to_msg(ref, now, self.world_frame, leader_ns,
                                              self.reference_msg)
        self.pub.publish(self.reference_msg)

    def _on_clock(self, msg):
        self.get_clock().set_ros_time_override(Time.from_msg(msg.clock))
        for stamp in self.clock.tick(time_to_ns(msg.clock)):   # t_k (first tick), t_{k+1}
            self.reference_msg = reference_to_msg(self.leader.reference(to_s(stamp)), stamp,
                                                  self.world_frame, stamp, self.reference_msg)
            self.pub.publish(self.reference_msg)

    def _service(self, response, ok, message):
        response.success, response.message = ok, message
        if ok:
            self.get_logger().info(message)
        return response

    def _start(self, _request, response):
        if self.lockstep:
            return self._service(response, False, 'lockstep: the leader follows /clock')
        if self.clock.running:
            return self._service(response, True, 'already running')
        if self.team_stopped:
            return self._service(response, False, 'the team stop is active (/team/estop): '
                                 'release it and arm the followers first')
        if self.team is not None:
            self.get_logger().warning(f'started by ~/start before the team was ready: '
                                      f'{self.team.describe()}')
        self._begin()
        return self._service(response, True,
                             f'started at t={to_s(self.clock.time(self._now())):.3f} s')

    def _pause(self, _request, response):
        if self.lockstep:
            return self._service(response, False, 'lockstep: the leader follows /clock')
        if not self.clock.pause(self._now()):
            return self._service(response, True, 'already paused')
        self._set_status(OK, 'paused', '')
        return self._service(response, True, f'paused at t={to_s(self.clock.offset_ns):.3f} s')

    def _reset(self, _request, response):
        if self.lockstep:
            return self._service(response, False, 'lockstep: the leader follows /clock')
        self.leader = build_leader(self.params.view)
        self.clock.reset()
        self.team = None
        self._set_status(OK, 'paused', '')
        return self._service(response, True, 'reset to t=0, paused (call ~/start)')


def main(args=None):
    """Entry point of ``virtual_leader``."""
    main_for(VirtualLeader, NAME)


if __name__ == '__main__':
    main()
