"""
The bringup's own rclpy node: progress display, controller-state collection, bag recording.

:class:`Monitor` runs one node on the team's domain (its own context) and

* shows the progress: the leader's time and the worst formation error ``||e_i||``
  the followers report, both read from ``/diagnostics`` (about one message per node
  and second, :meth:`Monitor.status`: the display costs the team no delivery per
  step, and the simulator builds no ``ground_truth`` for it);
* collects every ``/<robot>/controller_state`` row, so that a run without a bag
  still has the controller's estimates, weights and commanded voltages
  (:meth:`Monitor.controller_states`);
* with a bag (:class:`wmr_formation_ros.records.bag.BagWriter`) writes every contract topic
  as received (serialized CDR, receive time as timestamp); a topic that a follower's
  remap moved (``topics``, :func:`wmr_formation_ros.interface.remaps.team_topics`) is
  subscribed and recorded under its real name.

:meth:`Monitor.followers_publishing` names what the bringup waits for before it starts
the leader: every follower's voltage and controller-state publishers (and the
simulator's ground truth), where the remaps put them.

Without a bag the subscriptions are *passive*: they live on a node no executor
spins and their samples are taken in batches when the progress is shown (four
times a second) -- no Python callback per message, so the monitor costs the team
almost no CPU.  The controller state and ``/diagnostics`` are taken that way too
(deep reader history: several nodes publish on ``/diagnostics``).
"""

import importlib
import time

import numpy as np

from ..interface import contract
from ..interface.diagnostics import INDEX, SIZE
from ..interface.remaps import robot_topics

START_RESEND = 0.5   # s: repeat an unanswered ~/start request (idempotent)
STATE_DEPTH = 1000   # reader history of a passive controller_state subscription
DIAGNOSTICS_DEPTH = 100   # of a passive /diagnostics one (~1 message per node and s)
LEADER_ID = 'leader'   # hardware_id of the virtual leader's status (its ``leader_time``)


def message_class(msgtype):
    """Message class of ``pkg/msg/Type`` (without rosidl_runtime_py)."""
    package, _msg, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


class Monitor:
    """
    The bringup's node: progress, controller states and (optionally) a bag.

    Parameters
    ----------
    domain_id : int
        ROS domain of the team.
    robots : list of str
        Follower names.
    simulator : bool
        The team has a plant simulator (ground truth, ``/clock`` in lockstep).
    bag : BagWriter, optional
        Record every contract topic into it.
    progress : bool
        Subscribe to what the progress display needs.
    states : bool
        Collect every ``controller_state`` row (without a bag; off when the
        followers write their own records, ``state_record_dir``).
    topics : dict, optional
        ``{robot: {contract name: real topic}}``
        (:func:`wmr_formation_ros.interface.remaps.team_topics`): where the followers' remaps put
        their topics; subscribed and recorded under the real names.  Default: the
        contract names.
    pose_types : dict, optional
        ``{robot: message type}`` of a follower whose ``pose_type`` is not
        ``geometry_msgs/msg/PoseStamped`` (an Odometry or PoseWithCovarianceStamped pose
        source): its pose topic is subscribed and recorded with that type.

    """

    def __init__(self, domain_id, robots, simulator, bag=None, progress=True, states=True,
                 topics=None, pose_types=None):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.serialization import deserialize_message
        from rclpy.signals import SignalHandlerOptions
        self.rclpy, self.deserialize = rclpy, deserialize_message
        self.context = rclpy.Context()
        # args=[]: the bringup's own command line (its --remap texts) is not for rcl
        rclpy.init(args=[], context=self.context, domain_id=int(domain_id),
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('formation_bringup', context=self.context)
        try:  # the recorder must keep up with a lockstep team: the faster executor
            from rclpy.experimental import EventsExecutor
            self.executor = EventsExecutor(context=self.context)
        except ImportError:  # pragma: no cover - older rclpy
            self.executor = SingleThreadedExecutor(context=self.context)
        self.last_receipt = time.monotonic()
        self.executor.add_node(self.node)
        # without a bag, subscriptions live on a node no executor spins (taken on demand)
        self.passive = None if bag is not None else rclpy.create_node(
            'formation_bringup_progress', context=self.context,
            enable_rosout=False, start_parameter_services=False)
        self.robots = list(robots)
        self.bag = bag
        self.latest = {}
        self.states = {r: [] for r in self.robots}   # raw controller_state rows (CDR)
        self.diagnostics = []   # raw /diagnostics not yet read by status()
        self.leader_time = None
        self.errors = {r: float('nan') for r in self.robots}   # newest ||e_i|| reported
        if topics is None:
            topics = {r: robot_topics(r, simulator=simulator) for r in self.robots}
        self.owner = {}   # real topic name -> robot
        self.names = {r: dict(topics[r]) for r in self.robots}
        # wheel voltages first: within one wait the executor takes them before the
        # ground truth of the next step (bag.read_series aligns by receive order)
        topics = {}
        for robot in self.robots:
            for leaf, name in sorted(self.names[robot].items(),
                                     key=lambda kv: kv[0] != contract.WHEEL_VOLTAGES.name):
                topics[name] = contract.BY_NAME[leaf]
                self.owner[name] = robot
            msgtype = (pose_types or {}).get(robot, contract.POSE.msgtype)
            if msgtype != contract.POSE.msgtype:   # same name and QoS, the source's type
                pose = contract.POSE
                topics[self.names[robot][pose.name]] = contract.Topic(pose.name, msgtype,
                                                                      pose.qos)
        for topic in (contract.REFERENCE, contract.CLOCK, contract.DIAGNOSTICS):
            topics[topic.name] = topic
        self.topics = topics
        self.subscriptions = {}
        if self.passive is not None:   # only what status() reads, and the states
            self.wanted = {self.names[r][contract.CONTROLLER_STATE.name]
                           for r in self.robots} if states else set()
            if progress:
                self.wanted.add(contract.DIAGNOSTICS.name)
        else:
            self.wanted = set(topics)
        for name in topics:
            if name != contract.CLOCK.name:
                self.subscribe(name)

    @staticmethod
    def _lazy(topic):
        """Topics added to the bag at their first message (they may never come)."""
        return topic in (contract.CONTROLLER_STATE, contract.DIAGNOSTICS)

    def subscribe(self, name):
        """Subscribe (raw: serialized CDR) to one of the contract topics."""
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from ..ros.qos import profile as rclpy_profile
        if name not in self.wanted:
            return
        topic = self.topics[name]
        offered = rclpy_profile(topic.qos)
        durability = (DurabilityPolicy.TRANSIENT_LOCAL if topic.qos.transient_local
                      else DurabilityPolicy.VOLATILE)
        if self.passive is not None:
            depth = {contract.CONTROLLER_STATE: STATE_DEPTH,
                     contract.DIAGNOSTICS: DIAGNOSTICS_DEPTH}.get(topic, 1)
            self.subscriptions[name] = self.passive.create_subscription(
                message_class(topic.msgtype), name, lambda _data: None,
                QoSProfile(depth=depth, reliability=offered.reliability,
                           durability=durability), raw=True)
            return
        if self.bag is not None and not self._lazy(topic):
            self.bag.add(name, topic.msgtype, topic.qos.as_dict())
        # deep reader history: a busy recorder must not overwrite unread samples
        sub_qos = QoSProfile(depth=1000, reliability=offered.reliability, durability=durability)
        self.subscriptions[name] = self.node.create_subscription(
            message_class(topic.msgtype), name, lambda data: self._on_raw(name, topic, data),
            sub_qos, raw=True)

    def start_simulator(self, stop, timeout=30.0):
        """Call the lockstep simulator's ``~/start`` and wait for the answer."""
        from ..ros.team_arming import call_trigger
        # a response can be lost while the server still discovers our reader (the request
        # started the run; a repeated one answers 'already running')
        call_trigger(self.node, contract.START_SERVICE, self.spin, timeout,
                     lambda: bool(stop['count']), resend=START_RESEND)

    def followers_publishing(self, team_transport=False):
        """
        Real names of the topics whose publishers the bringup waits for.

        Per robot ``wheel_voltages`` (with ``team_transport``: ``/team/wheel_voltages``
        instead), ``controller_state`` and ``ground_truth``.
        """
        wait = (contract.CONTROLLER_STATE, contract.GROUND_TRUTH) + (
            () if team_transport else (contract.WHEEL_VOLTAGES,))
        names = [name for name, topic in self.topics.items()
                 if name in self.owner and topic in wait]
        return names + ([contract.TEAM_WHEEL_VOLTAGES.name] if team_transport else [])

    def matched(self, names):
        """Return whether every topic of ``names`` has a (matched) publisher."""
        return all(self.subscriptions[t].get_publisher_count() > 0 if t in self.subscriptions
                   else self.node.count_publishers(t) > 0 for t in names)

    def drain(self, quiet=0.5, timeout=15.0):
        """Spin until no per-step message arrived for ``quiet`` s (the recorder catches up)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and time.monotonic() - self.last_receipt < quiet:
            self.spin(0.05)
            self.take()

    def _on_raw(self, name, topic, data):
        self._received(topic)
        if self.bag is not None:
            if self._lazy(topic):
                self.bag.add(name, topic.msgtype, topic.qos.as_dict())
            self.bag.write(name, time.time_ns(), data)
        self._keep(name, topic, data)

    def _received(self, topic):
        # /diagnostics (~1 Hz per node) goes on after the last step: not a sign that the
        # recorder is still catching up (drain would wait for its timeout)
        if topic is not contract.DIAGNOSTICS:
            self.last_receipt = time.monotonic()

    def _keep(self, name, topic, data):
        if topic is contract.CONTROLLER_STATE:
            self.states[self.owner[name]].append(data)
        elif topic is contract.DIAGNOSTICS:
            self.diagnostics.append(data)
        self.latest[name] = data

    def spin(self, seconds):
        """Process callbacks for about ``seconds``."""
        deadline = time.monotonic() + seconds
        while True:
            left = deadline - time.monotonic()
            self.executor.spin_once(timeout_sec=max(0.0, min(0.05, left)))
            if time.monotonic() >= deadline:
                return

    def take(self):
        """Passive subscriptions: take every queued sample (the newest stays in ``latest``)."""
        if self.passive is None:
            return
        for name, sub in self.subscriptions.items():
            topic = self.topics[name]
            with sub.handle:
                while True:
                    taken = sub.handle.take_message(sub.msg_type, True)
                    if taken is None:
                        break
                    self._received(topic)
                    self._keep(name, topic, taken[0])

    def controller_states(self):
        """Return ``{robot: (K, SIZE) array}`` of the collected controller-state rows."""
        from std_msgs.msg import Float64MultiArray
        self.take()
        out = {}
        for robot, rows in self.states.items():
            data = [np.asarray(self.deserialize(r, Float64MultiArray).data) for r in rows]
            data = [d for d in data if d.shape == (SIZE,)]
            out[robot] = np.array(data).reshape(-1, SIZE)
        return out

    def status(self):
        """
        Return ``(leader time s, max ||e_i||)`` from the newest ``/diagnostics``, or None.

        The time is the leader's ``leader_time`` (simulated in lockstep), the error
        the largest ``||(e1, e2)||`` the followers report (their measured formation
        error, NaN until one reports); None until the leader reported.
        """
        from diagnostic_msgs.msg import DiagnosticArray
        self.take()
        for data in self.diagnostics:
            for status in self.deserialize(data, DiagnosticArray).status:
                values = {kv.key: kv.value for kv in status.values}
                try:
                    if status.hardware_id == LEADER_ID and 'leader_time' in values:
                        self.leader_time = float(values['leader_time'])
                    elif status.hardware_id in self.errors and 'e1' in values:
                        self.errors[status.hardware_id] = float(
                            np.hypot(float(values['e1']), float(values['e2'])))
                except (KeyError, ValueError):   # another node's status of that name
                    continue
        self.diagnostics.clear()
        if self.leader_time is None:
            return None
        errors = [e for e in self.errors.values() if np.isfinite(e)]
        return self.leader_time, max(errors) if errors else float('nan')

    def close(self):
        """Destroy the node and shut its context down."""
        self.executor.shutdown()
        if self.passive is not None:
            self.passive.destroy_node()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def state_stamps(rows):
    """Stamps (ns, int64) of controller-state rows (K, SIZE)."""
    return np.round(np.asarray(rows)[:, INDEX['t']] * 1e9).astype(np.int64)
