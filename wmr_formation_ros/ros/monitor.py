"""
The bringup's own rclpy node: progress display, controller-state collection, bag recording.

:class:`Monitor` runs one node on the team's domain (its own context) and

* shows the progress: simulated time and the worst formation error ``||e_i||`` from
  ``/<robot>/ground_truth`` (``pose`` without simulator) and the leader reference
  (:meth:`Monitor.status`);
* collects every ``/<robot>/controller_state`` row, so that a run without a bag
  still has the controller's estimates, weights and commanded voltages
  (:meth:`Monitor.controller_states`);
* with a bag (:class:`wmr_formation_ros.bag.BagWriter`) writes every contract topic
  as received (serialized CDR, receive time as timestamp).

Without a bag the subscriptions are *passive*: they live on a node no executor
spins and their samples are taken in batches when the progress is shown (four
times a second) -- no Python callback per message, so the monitor costs the team
almost no CPU.  The controller state is taken that way too (reliable, deep reader
history); the progress topics keep only their newest sample.
"""

import importlib
import time

import numpy as np

from .. import contract
from ..core.formation import output
from ..core.geometry import quaternion_to_yaw
from ..diagnostics import INDEX, SIZE

START_RESEND = 0.5   # s: repeat an unanswered ~/start request (idempotent)
STATE_DEPTH = 1000   # reader history of a passive controller_state subscription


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
    rho, theta : array_like, shape (N,)
        Formation vectors (m, rad), for the progress display.
    simulator : bool
        The team has a plant simulator (ground truth, ``/clock`` in lockstep).
    bag : BagWriter, optional
        Record every contract topic into it.
    progress : bool
        Subscribe to what the progress display needs.
    states : bool
        Collect every ``controller_state`` row (without a bag; off when the
        followers write their own records, ``state_record_dir``).

    """

    def __init__(self, domain_id, robots, rho, theta, simulator, bag=None, progress=True,
                 states=True):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.serialization import deserialize_message
        from rclpy.signals import SignalHandlerOptions
        self.rclpy, self.deserialize = rclpy, deserialize_message
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(domain_id),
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
        self.robots, self.rho, self.theta = list(robots), np.asarray(rho), np.asarray(theta)
        self.bag = bag
        self.source = contract.pose_source(simulator)
        self.latest = {}
        self.states = {r: [] for r in self.robots}   # raw controller_state rows (CDR)
        self.first_stamp = None
        topics = {}
        # wheel voltages first: within one wait the executor takes them before the
        # ground truth of the next step (bag.read_series aligns by receive order)
        for robot in self.robots:
            for name, topic in sorted(contract.robot_topics(robot, simulator).items(),
                                      key=lambda kv: kv[1] is not contract.WHEEL_VOLTAGES):
                topics[name] = topic
        for topic in (contract.REFERENCE, contract.CLOCK, contract.DIAGNOSTICS):
            topics[topic.name] = topic
        self.topics = topics
        self.subscriptions = {}
        if self.passive is not None:   # only what status() reads, and the states
            self.wanted = {contract.CONTROLLER_STATE.of(r) for r in self.robots} \
                if states else set()
            if progress:
                self.wanted |= {contract.REFERENCE.name} | {
                    self.source.of(r) for r in self.robots}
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
        from .qos import profile as rclpy_profile
        if name not in self.wanted:
            return
        topic = self.topics[name]
        offered = rclpy_profile(topic.qos)
        durability = (DurabilityPolicy.TRANSIENT_LOCAL if topic.qos.transient_local
                      else DurabilityPolicy.VOLATILE)
        if self.passive is not None:
            depth = STATE_DEPTH if topic is contract.CONTROLLER_STATE else 1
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
        from std_srvs.srv import Trigger
        client = self.node.create_client(Trigger, contract.START_SERVICE)
        deadline = time.monotonic() + timeout
        while not client.service_is_ready():
            if stop['count'] or time.monotonic() > deadline:
                raise RuntimeError(f'{contract.START_SERVICE} is not available')
            self.spin(0.05)
        future = client.call_async(Trigger.Request())
        resend = time.monotonic() + START_RESEND
        while not future.done():
            if stop['count'] or time.monotonic() > deadline:
                raise RuntimeError(f'{contract.START_SERVICE} did not answer')
            if time.monotonic() > resend:
                # a response can be lost while the server still discovers our reader
                # (the request started the run; a repeated one answers 'already running')
                future = client.call_async(Trigger.Request())
                resend = time.monotonic() + START_RESEND
            self.spin(0.05)
        self.node.destroy_client(client)

    def matched(self, names):
        """Return whether every topic of ``names`` has a (matched) publisher."""
        return all(self.subscriptions[t].get_publisher_count() > 0 if t in self.subscriptions
                   else self.node.count_publishers(t) > 0 for t in names)

    def drain(self, quiet=0.5, timeout=15.0):
        """Spin until no message arrived for ``quiet`` s (the recorder catches up)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and time.monotonic() - self.last_receipt < quiet:
            self.spin(0.05)
            self.take()

    def _on_raw(self, name, topic, data):
        self.last_receipt = time.monotonic()
        if self.bag is not None:
            if self._lazy(topic):
                self.bag.add(name, topic.msgtype, topic.qos.as_dict())
            self.bag.write(name, time.time_ns(), data)
        self._keep(name, topic, data)

    def _keep(self, name, topic, data):
        if topic is contract.CONTROLLER_STATE:
            self.states[name.split('/')[1]].append(data)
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
                    self.last_receipt = time.monotonic()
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
        """Return ``(simulated seconds, max ||e_i||)`` from the newest messages, or None."""
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Odometry
        from trajectory_msgs.msg import MultiDOFJointTrajectory
        from .conversions import msg_to_reference, time_to_ns
        self.take()
        raw = [self.latest.get(self.source.of(r)) for r in self.robots]
        if raw[0] is None:
            return None
        odometry = self.source is contract.GROUND_TRUTH
        cls = Odometry if odometry else PoseStamped
        msgs = [self.deserialize(d, cls) if d is not None else None for d in raw]
        stamp = time_to_ns(msgs[0].header.stamp)
        if self.first_stamp is None:
            self.first_stamp = stamp
        t = (stamp - self.first_stamp) * 1e-9
        reference = self.latest.get(contract.REFERENCE.name)
        if reference is None:
            return t, float('nan')
        _s, _f, ref = msg_to_reference(self.deserialize(reference, MultiDOFJointTrajectory))
        poses = np.full((len(self.robots), 3), np.nan)
        for i, msg in enumerate(msgs):
            if msg is None:
                continue
            pose = msg.pose.pose if odometry else msg.pose
            q = pose.orientation
            poses[i] = pose.position.x, pose.position.y, quaternion_to_yaw([q.x, q.y, q.z, q.w])
        e = output(poses, self.rho, self.theta) - ref.p[:2]
        return t, float(np.nanmax(np.linalg.norm(e, axis=1)))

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
