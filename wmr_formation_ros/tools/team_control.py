"""
``wmr-formation arm | stop | start | status | heartbeat``: talk to a running team (issue #19).

The venv has no ``ros2`` CLI, so these subcommands are the operator's hands on a
team that runs on the network (``ROS_DOMAIN_ID`` of the environment or
``--domain-id``; docs/hardware.md, "Operating a team"):

* ``stop`` -- the team stop: ``/team/estop`` true from this process at once, then
  ``/team/stop`` of the ``team_guard`` (its latch outlives this process), every
  follower's ``~/disarm`` and the leader's ``~/pause`` (belt and braces: a stop must
  not depend on one node).  Exit status 1 if a follower did not confirm.
* ``arm`` -- release the stop: ``/team/release`` when a stop authority is on the graph
  (a ``/team/estop`` publisher or the release service: this process never overrules
  it); only when there is none, ``/team/estop`` false from this process.  Then arm
  every follower (each refuses until its inputs are good,
  :func:`~.ros.team_arming.arm_team`).  Nothing moves until ``start``.
* ``start`` -- ``/virtual_leader/start`` (refused while the stop is latched).
* ``status`` -- listen to ``/diagnostics`` and print one line per follower (state,
  armed, team stop, message), the leader and the guard.
* ``heartbeat`` -- publish ``/team/heartbeat`` at ``--rate`` Hz until Ctrl-C: with
  the guard's ``heartbeat_timeout`` set, ending it (or losing this computer) stops
  the team (a dead man's switch).

The followers are found on the graph (their ``~/arm`` services) unless ``--robots``
names them.  The ROS-free parts (:func:`followers_of`, :func:`status_lines`) are
unit-tested; the subcommands are tested over DDS (test/test_ros_team_stop.py).
"""

import os
import re
import signal
import sys
import time

from ..interface import contract

ARM_SERVICE = re.compile(r'^/(?P<robot>[^/]+(?:/[^/]+)*)/follower_controller/arm$')
LEADER = '/virtual_leader'
DISCOVERY_S = 5.0   # s at most to wait for the team's nodes to be discovered
STABLE_ROUNDS = 4      # discovery has settled when the followers found are unchanged for 1 s
EXTRA_LISTEN_S = 3.0   # s more for a node on the graph that has not reported yet
TEAM_NODES = ('virtual_leader', 'team_guard')   # reported after the followers, when running


def followers_of(service_names):
    """Robot names of every ``/<robot>/follower_controller/arm`` service, sorted."""
    robots = {m.group('robot') for m in map(ARM_SERVICE.match, service_names) if m}
    return sorted(robots)


def awaited_statuses(team, node_names):
    """
    Return the status names ``wmr-formation status`` waits for.

    Every follower of ``team``, and the leader and the guard when a node of that name is
    on the graph (``node_names``).  A node that is running but whose 1 Hz report came
    after the listening window (a loaded computer) is waited for, instead of being left
    out of the lines.
    """
    return ([f'{robot}/follower_controller' for robot in team]
            + [name for name in TEAM_NODES if name in set(node_names)])


def status_lines(statuses):
    """
    Lines of ``wmr-formation status`` from the newest status of each node.

    ``statuses`` maps a ``DiagnosticStatus`` name to ``(level, message, values)``
    (``values`` a dict).  Followers first (name ``<robot>/follower_controller``),
    then the leader and the guard; other statuses are left out.
    """
    lines = []
    suffix = '/follower_controller'
    for name in sorted(n for n in statuses if n.endswith(suffix)):
        _level, message, values = statuses[name]
        lines.append(f"{name[:-len(suffix)]:<16} {values.get('state', '?'):<10} "
                     f"armed={values.get('armed', '?'):<5} "
                     f"team_stop={values.get('team_stop', '?'):<5} {message}")
    for name in TEAM_NODES:
        if name in statuses:
            _level, message, values = statuses[name]
            lines.append(f"{name:<16} {values.get('state', '?'):<10} {message}")
    return lines


class TeamClient:
    """One rclpy node on the team's domain, with the calls the subcommands make."""

    def __init__(self, domain_id=None):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        self.rclpy = rclpy
        self.context = rclpy.Context()
        domain = int(os.environ.get('ROS_DOMAIN_ID') or 0) if domain_id is None \
            else int(domain_id)
        rclpy.init(context=self.context, domain_id=domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f'wmr_formation_operator_{os.getpid()}',
                                      context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.estop_pub = None

    def spin(self, seconds):
        """Process callbacks for about ``seconds``."""
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return
            self.executor.spin_once(timeout_sec=min(left, 0.05))

    def robots(self, named=None, wait=DISCOVERY_S):
        """``named`` (comma-separated) or every follower found within ``wait`` s."""
        if named:
            return [r.strip().strip('/') for r in named.split(',') if r.strip()]
        found, stable, end = [], 0, time.monotonic() + wait
        while time.monotonic() < end:
            self.spin(0.25)
            now = followers_of(n for n, _t in self.node.get_service_names_and_types())
            stable = stable + 1 if now and now == found else 0
            found = now
            if stable >= STABLE_ROUNDS:   # unchanged for ~1 s: discovery settled
                break
        return found

    def has_service(self, name, wait=DISCOVERY_S):
        """Whether ``name`` has a server within ``wait`` s."""
        from std_srvs.srv import Trigger
        client = self.node.create_client(Trigger, name)
        try:
            end = time.monotonic() + wait
            while not client.service_is_ready():
                if time.monotonic() > end:
                    return False
                self.spin(0.05)
            return True
        finally:
            self.node.destroy_client(client)

    def guard_present(self, wait=DISCOVERY_S):
        """
        Whether a team stop authority is on the graph (within ``wait`` s of discovery).

        A publisher on ``/team/estop`` (the ``team_guard``, or a lab's e-stop node) or a
        ``/team/release`` server: then only that authority may release the stop.
        """
        end = time.monotonic() + wait
        while True:
            if self.node.count_publishers(contract.TEAM_ESTOP.name) > 0:
                return True
            names = {n for n, _t in self.node.get_service_names_and_types()}
            if contract.TEAM_RELEASE_SERVICE in names:
                return True
            if time.monotonic() > end:
                return False
            self.spin(0.1)

    def trigger(self, name, timeout=5.0):
        """Call a ``std_srvs/Trigger``; return ``(success, message)`` (never raises)."""
        from ..ros.team_arming import call_trigger
        try:
            return True, call_trigger(self.node, name, self.spin, timeout)
        except RuntimeError as exc:
            return False, str(exc)

    def publish_estop(self, stopped, wait=1.0):
        """Publish ``/team/estop`` (latched while this process lives); wait for acks."""
        from rclpy.duration import Duration
        from std_msgs.msg import Bool
        from ..ros import qos
        if self.estop_pub is None:
            self.estop_pub = self.node.create_publisher(Bool, contract.TEAM_ESTOP.name,
                                                        qos.of(contract.TEAM_ESTOP))
        end = time.monotonic() + wait
        while self.estop_pub.get_subscription_count() == 0 and time.monotonic() < end:
            self.spin(0.05)
        self.estop_pub.publish(Bool(data=bool(stopped)))
        self.estop_pub.wait_for_all_acked(Duration(seconds=wait))
        return self.estop_pub.get_subscription_count()

    def statuses(self, seconds, wait=DISCOVERY_S, robots=None):
        """Newest ``(level, message, values)`` of every ``/diagnostics`` status name."""
        from diagnostic_msgs.msg import DiagnosticArray
        from ..ros import qos
        newest = {}

        def take(msg):
            for status in msg.status:
                newest[status.name] = (status.level[0] if isinstance(status.level, bytes)
                                       else int(status.level), status.message,
                                       {kv.key: kv.value for kv in status.values})
        sub = self.node.create_subscription(DiagnosticArray, contract.DIAGNOSTICS.name, take,
                                            qos.requested(contract.DIAGNOSTICS))
        # discovery first (every publisher matched and the count stable), then listen:
        # the nodes report about once a second
        count, end = -1, time.monotonic() + wait
        while time.monotonic() < end:
            self.spin(0.3)
            now = sub.get_publisher_count()
            if now and now == count:
                break
            count = now
        self.spin(seconds)
        # a follower of the team, the leader or the guard (found on the graph) that has
        # not reported yet
        team = self.robots(robots, wait=wait)
        awaited = awaited_statuses(team, self.node.get_node_names())
        end = time.monotonic() + EXTRA_LISTEN_S
        while time.monotonic() < end:
            if all(name in newest for name in awaited):
                break
            self.spin(0.1)
        for robot in team:
            newest.setdefault(f'{robot}/follower_controller',
                              (None, 'no diagnostics received', {'state': 'unknown'}))
        self.node.destroy_subscription(sub)
        return newest

    def close(self):
        """Destroy the node and shut the context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def _client(args):
    return TeamClient(args.domain_id)


def cmd_stop(args):
    """Stop the team: the latch, the guard's stop, every follower disarmed, the leader paused."""
    team = _client(args)
    failed = []
    try:
        # first the latch itself: every follower and the leader act on it at once
        matched = team.publish_estop(True, wait=args.wait)
        print(f'{contract.TEAM_ESTOP.name}: true ({matched} subscribers acknowledged)')
        if team.guard_present(wait=1.0):
            _ok, message = team.trigger(contract.TEAM_STOP_SERVICE, timeout=args.wait)
            print(f'{contract.TEAM_STOP_SERVICE}: {message}')
        else:
            print(f'{contract.TEAM_STOP_SERVICE}: no team_guard on the graph')
        for robot in team.robots(args.robots, wait=args.wait):
            ok, message = team.trigger(f'/{robot}/follower_controller/disarm')
            print(f'{robot}: {message}')
            if not ok:
                failed.append(robot)
        if team.has_service(f'{LEADER}/pause', wait=0.5):
            print(f'virtual_leader: {team.trigger(f"{LEADER}/pause")[1]}')
    finally:
        team.close()
    if failed:
        print(f'not confirmed: {", ".join(failed)}', file=sys.stderr)
        return 1
    return 0


def cmd_arm(args):
    """Release the team stop and arm every follower (nothing moves until ``start``)."""
    from ..ros.team_arming import arm_team
    team = _client(args)
    try:
        if team.guard_present(wait=args.wait):
            # only the stop's owner releases it: never overrule a guard from here
            ok, message = team.trigger(contract.TEAM_RELEASE_SERVICE,
                                       timeout=args.wait + 5.0)
            print(f'{contract.TEAM_RELEASE_SERVICE}: {message}')
            if not ok:
                return 1
        else:
            team.publish_estop(False)
            print(f'{contract.TEAM_ESTOP.name}: false (no team_guard and no other stop '
                  'publisher on the graph)')
        robots = team.robots(args.robots, wait=args.wait)
        if not robots:
            print('no follower found (is the team running on this ROS_DOMAIN_ID?)',
                  file=sys.stderr)
            return 1
        try:
            answers = arm_team(team.node, robots, team.spin, args.timeout)
        except RuntimeError as exc:
            print(str(exc), file=sys.stderr)
            return 1
        for robot in robots:
            print(f'{robot}: {answers[robot]}')
        print('armed; the leader moves on `wmr-formation start`')
        return 0
    finally:
        team.close()


def cmd_start(args):
    """Start (or resume) the virtual leader."""
    team = _client(args)
    try:
        ok, message = team.trigger(f'{LEADER}/start', timeout=args.wait + 5.0)
        print(f'virtual_leader: {message}')
        return 0 if ok else 1
    finally:
        team.close()


def cmd_status(args):
    """Print each follower's mode, the leader's and the guard's state."""
    team = _client(args)
    try:
        lines = status_lines(team.statuses(args.seconds, args.wait, args.robots))
    finally:
        team.close()
    if not lines:
        print(f'no follower, leader or guard reported on /diagnostics within {args.seconds:g} s',
              file=sys.stderr)
        return 1
    print('\n'.join(lines))
    return 0


def cmd_heartbeat(args):
    """Publish the operator heartbeat until Ctrl-C (or SIGTERM)."""
    from std_msgs.msg import Empty
    from ..ros import qos
    team = _client(args)
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    try:
        pub = team.node.create_publisher(Empty, contract.TEAM_HEARTBEAT.name,
                                         qos.of(contract.TEAM_HEARTBEAT))
        print(f'{contract.TEAM_HEARTBEAT.name} at {args.rate:g} Hz; Ctrl-C ends it '
              '(the team stops if the guard watches the heartbeat)', flush=True)
        period = 1.0 / args.rate
        while not stop:
            pub.publish(Empty())
            team.spin(period)
    finally:
        team.close()
    return 0


def register(sub):
    """Add the operator subcommands to the ``wmr-formation`` parser."""
    from .inputs import positive_float

    commands = (
        ('stop', cmd_stop, 'stop the running team: disarm every follower, pause the leader, '
         'latch /team/estop', True),
        ('arm', cmd_arm, 'release the team stop and arm every follower', True),
        ('start', cmd_start, "start (or resume) the running team's leader", False),
        ('status', cmd_status, "print each follower's mode, the leader and the guard", True),
        ('heartbeat', cmd_heartbeat, 'publish /team/heartbeat until Ctrl-C', False))
    parsers = {}
    for name, func, text, robots in commands:
        p = parsers[name] = sub.add_parser(name, help=text)
        p.add_argument('--domain-id', type=int,
                       help='ROS_DOMAIN_ID of the team (default: $ROS_DOMAIN_ID, else 0)')
        p.add_argument('--wait', type=positive_float, default=DISCOVERY_S,
                       help='s to wait for the team to be discovered')
        if robots:
            p.add_argument('--robots',
                           help='comma-separated followers (default: every one found)')
        p.set_defaults(func=func)
    parsers['arm'].add_argument('--timeout', type=positive_float, default=20.0,
                                help='s until every follower must have accepted ~/arm')
    parsers['status'].add_argument('--seconds', type=positive_float, default=1.5,
                                   help='s to listen to /diagnostics once its publishers are '
                                   'discovered')
    parsers['heartbeat'].add_argument('--rate', type=positive_float, default=5.0, help='Hz')
