"""
The test side of one follower over DDS: what it is sent, what it answers (issue #20).

:class:`FollowerDriver` is the one driver of the DDS tests for one ``follower_controller``:
it collects the follower's ``wheel_voltages`` (with their receipt times), its
``controller_state`` rows and its ``/diagnostics`` status, publishes a standing leader
reference and scripted poses (:func:`ros_test_utils.connect_follower`), re-sends a pose
until it is answered, and calls ``~/arm``, ``~/disarm`` and ``~/set_parameters``.
A test that needs more (an expected voltage, a moving leader) subclasses it.
"""

from functools import cached_property
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.qos import QoSProfile
from ros_test_utils import connect_follower
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from wmr_formation_ros.core.leader import Reference
from wmr_formation_ros.core.timing import to_s
from wmr_formation_ros.interface.diagnostics import INDEX, status_name
from wmr_formation_ros.ros import qos
from wmr_formation_ros.ros.conversions import pose_to_msg, reference_to_msg, time_to_ns

# the standing leader of these tests: at rest at (0.2 m, 0.1 m, 0.05 rad)
STANDING = Reference(0.0, np.array([0.2, 0.1, 0.05]), np.zeros(3), np.zeros(3))
REFERENCE_LAG_NS = 2_000_000   # references are stamped 2 ms before the pose they serve
# a reader that keeps what arrived while this process was not scheduled (reliable)
DEEP = QoSProfile(depth=500)


def parameter(name, value):
    """
    Return an ``rcl_interfaces/Parameter`` message.

    Parameters
    ----------
    name : str
        The parameter's name.
    value : str, list of float or float
        A string, a double array or a double (ints are sent as doubles).

    Returns
    -------
    rcl_interfaces.msg.Parameter

    """
    if isinstance(value, str):
        v = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    elif isinstance(value, list):
        v = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=value)
    else:
        v = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))
    return ParameterMsg(name=name, value=v)


class FollowerDriver:
    """
    Test side of one follower: reference and pose publisher, answer collector.

    Parameters
    ----------
    probe : ros_test_utils.ProbeNode
        The test's node.
    robot : str
        The follower's namespace (``/<robot>/follower_controller``).
    answer_topic : str
        What answers a pose: ``controller_state`` (the row of the pose's stamp) or
        ``wheel_voltages`` (exactly one message); any other topic name of the follower
        (relative to ``/<robot>/``) is only waited for when connecting.
    states, diagnostics : bool
        Subscribe ``controller_state`` (the follower publishes it only while
        subscribed) and ``/diagnostics``.
    state_qos : rclpy.qos.QoSProfile
        The profile of the ``controller_state`` reader.
    stamped : bool
        Subscribe ``wheel_voltages_stamped`` (published while subscribed): every
        command with the follower's own stamp (the pose's, or its clock's for a
        watchdog zero), kept by a deep reader.
    connect : bool
        Create the reference and pose publishers and wait for the follower; ``False``
        for a test that publishes itself (a team, a relay) and only listens here.
    start, drift : sequence of 3 float
        The scripted pose of step ``k`` is ``start + k * drift`` (m, m, rad).

    Attributes
    ----------
    voltages : list of ndarray (2,)
        Every ``wheel_voltages`` message, in arrival order.
    voltage_times : list of float
        Their receipt times (``time.monotonic()``, s).
    states, state_times : list of ndarray, list of float
        Every ``controller_state`` row and its receipt time.
    diagnostics : list of diagnostic_msgs.msg.DiagnosticStatus
        The follower's ``/diagnostics`` statuses, in arrival order.
    stamped : list of sensor_msgs.msg.JointState
        Every ``wheel_voltages_stamped`` message, in arrival order.
    k : int
        The next step of the pose script.

    """

    tries = 4   # publications of a pose in :meth:`send`, 1 s apart

    def __init__(self, probe, robot='follower_1', answer_topic='controller_state', *,
                 states=True, diagnostics=True, state_qos=qos.VOLTAGES, stamped=False,
                 connect=True, start=(-1.0, 1.0, 0.0), drift=(0.01, 0.0, 0.01)):
        node = probe.node
        self.probe, self.robot = probe, robot
        self.node_name = f'/{robot}/follower_controller'
        self.answer_topic = answer_topic
        self.start, self.drift = np.asarray(start, float), np.asarray(drift, float)
        self.voltages, self.voltage_times = [], []
        self.states, self.state_times = [], []
        self.diagnostics, self.stamped = [], []
        node.create_subscription(Float64MultiArray, f'/{robot}/wheel_voltages',
                                 self._on_voltages, qos.VOLTAGES)
        if states:
            node.create_subscription(Float64MultiArray, f'/{robot}/controller_state',
                                     self._on_state, state_qos)
        if diagnostics:
            node.create_subscription(
                DiagnosticArray, '/diagnostics',
                lambda m: self.diagnostics.extend(s for s in m.status
                                                  if s.name == status_name(robot)), 10)
        if stamped:
            node.create_subscription(JointState, f'/{robot}/wheel_voltages_stamped',
                                     self.stamped.append, DEEP)
        self.ref_pub = self.pose_pub = None
        if connect:
            self.ref_pub, self.pose_pub = connect_follower(probe, robot, answer_topic)
        self.k = 0
        self.last_stamp = None      # stamp of the last pose answered by :meth:`good`
        self.first_publish = None   # monotonic time before :meth:`send` first published

    def _on_voltages(self, msg):
        self.voltage_times.append(time.monotonic())
        self.voltages.append(np.array(msg.data))

    def _on_state(self, msg):
        self.state_times.append(time.monotonic())
        self.states.append(np.array(msg.data))

    # -- what is sent ---------------------------------------------------------
    def now_ns(self):
        """Return a wall-clock stamp (ns): the clock of a real-time follower."""
        return time.time_ns()

    def pose(self, k):
        """Return the scripted pose of step ``k``: ``start + k * drift``, shape (3,)."""
        return self.start + k * self.drift

    def pose_msg(self, stamp=None, frame='world'):
        """Return the scripted pose of the current step at ``stamp`` (default: now)."""
        return pose_to_msg(self.pose(self.k), self.now_ns() if stamp is None else stamp, frame)

    def reference(self, stamp, frame='world', corrupt=None, pub=None):
        """
        Publish the standing leader reference stamped ``stamp`` (ns).

        ``corrupt(msg)`` edits the message before it is sent; ``pub``: another
        reference publisher (a second leader).
        """
        msg = reference_to_msg(STANDING, stamp, frame)
        if corrupt is not None:
            corrupt(msg)
        (pub or self.ref_pub).publish(msg)

    def send(self, msg, timeout=1.0):
        """
        Publish a pose, again after ``timeout`` s unanswered (best effort may lose it).

        Returns
        -------
        ndarray
            The answer: the ``controller_state`` row of the pose's stamp, or the one
            ``wheel_voltages`` message that followed (AssertionError on a second one).

        """
        if self.answer_topic == 'controller_state':
            t, first = to_s(time_to_ns(msg.header.stamp)), len(self.states)

            def answer():
                return next((r for r in self.states[first:] if r[INDEX['t']] == t), None)
        else:
            first = len(self.voltages)

            def answer():
                return self.voltages[first] if len(self.voltages) > first else None
        self.first_publish = time.monotonic()   # before the follower can have received it
        for _ in range(self.tries):
            self.pose_pub.publish(msg)
            try:
                self.probe.spin_until(lambda: answer() is not None, timeout, 'the answer')
                break
            except AssertionError:
                continue
        else:
            raise AssertionError('no answer to a pose')
        if self.answer_topic != 'controller_state':
            assert len(self.voltages) == first + 1, 'no single answer to a pose'
        return answer()

    def good(self, ref=True):
        """One valid step stamped now (after a fresh reference); return its answer."""
        stamp = self.now_ns()
        if ref:
            self.reference(stamp - REFERENCE_LAG_NS)
            self.probe.spin_for(0.01)
        row = self.send(pose_to_msg(self.pose(self.k), stamp, 'world'))
        self.last_stamp = stamp
        self.k += 1
        return row

    def bad(self, msg):
        """Send a pose that must be rejected; return its answer."""
        self.k += 1
        return self.send(msg)

    def steps(self, n, ref_pub=None, period=0.015, settle=0.1):
        """
        Send ``n`` reference + pose pairs at about 50 Hz, not waiting for answers.

        Each pose is stamped now, its reference 2 ms earlier, 5 ms before the pose;
        ``period`` s are spun after each pose, ``settle`` s after the last.

        Returns
        -------
        list of int
            The poses' stamps (ns).

        """
        stamps = []
        for _ in range(n):
            stamp = self.now_ns()
            self.reference(stamp - REFERENCE_LAG_NS, pub=ref_pub)
            self.probe.spin_for(0.005)
            self.pose_pub.publish(pose_to_msg(self.pose(self.k), stamp, 'world'))
            stamps.append(stamp)
            self.k += 1
            self.probe.spin_for(period)
        self.probe.spin_for(settle)
        return stamps

    # -- services ------------------------------------------------------------
    @cached_property
    def arm_client(self):
        """``~/arm`` of the follower."""
        return self.probe.node.create_client(Trigger, f'{self.node_name}/arm')

    @cached_property
    def disarm_client(self):
        """``~/disarm`` of the follower."""
        return self.probe.node.create_client(Trigger, f'{self.node_name}/disarm')

    @cached_property
    def setter(self):
        """``~/set_parameters`` of the follower."""
        return self.probe.node.create_client(SetParameters, f'{self.node_name}/set_parameters')

    def trigger(self, client, timeout=20.0):
        """Call a ``Trigger`` service (re-sent each second); return the response."""
        return self.probe.call(client, Trigger.Request(), timeout=timeout, resend=1.0)

    def arm(self, timeout=20.0):
        """Send steps and call ``~/arm`` until it succeeds (the reference may match late)."""
        deadline = time.monotonic() + timeout
        while True:
            self.steps(5)
            answer = self.trigger(self.arm_client)
            if answer.success:
                return answer
            assert time.monotonic() < deadline, answer.message

    def set_parameters(self, values, timeout=20.0):
        """Set ``values`` (pairs of name and value) in one request; return the results."""
        request = SetParameters.Request(parameters=[parameter(n, v) for n, v in values])
        return self.probe.call(self.setter, request, timeout=timeout).results

    def set_parameter(self, name, value, timeout=20.0):
        """Set one parameter; return its ``SetParametersResult``."""
        return self.set_parameters([(name, value)], timeout)[0]

    # -- what it reports ------------------------------------------------------
    def status(self):
        """Newest diagnostics ``{key: value}`` with ``level``/``message`` (waits 10 s)."""
        self.probe.spin_until(lambda: self.diagnostics, 10, 'diagnostics')
        s = self.diagnostics[-1]
        return dict({kv.key: kv.value for kv in s.values}, level=s.level[0], message=s.message)
