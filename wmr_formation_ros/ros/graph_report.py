"""
What a node tells about its place in the ROS graph: generic diagnostics, QoS refusals.

* :func:`status_array`: a one-status ``diagnostic_msgs/DiagnosticArray`` with
  free key-values (the follower's own layout is :mod:`wmr_formation_ros.interface.diagnostics`).
* :class:`IncompatibleQoS`: subscription event callbacks that turn DDS's silent
  refusal of a publisher (its offered QoS cannot serve the requested one) into one
  error line naming the topic, the policy and what this node requests, and hand the
  same text to the node for its ``/diagnostics``;
* :class:`QoSReports`: a node's subscriptions as :func:`..interface.contract.requested`
  says, their start-up note and their refusals as one ERROR status.
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import DurabilityPolicy, qos_policy_name_from_kind, ReliabilityPolicy

from .conversions import ns_to_time
from ..interface.diagnostics import ERROR


def status_array(stamp_ns, name, hardware_id, level, message, values=()):
    """
    Build a ``DiagnosticArray`` of one status.

    Parameters
    ----------
    stamp_ns : int
        ns, header stamp.
    name, hardware_id, message : str
        Fields of the ``DiagnosticStatus``.
    level : int
        ``OK`` (0), ``WARN`` (1) or ``ERROR`` (2).
    values : iterable of (str, object)
        Key-values; the values are converted with ``str``.

    """
    status = DiagnosticStatus(level=bytes([int(level)]), name=name, message=message,
                              hardware_id=hardware_id,
                              values=[KeyValue(key=k, value=str(v)) for k, v in values])
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = ns_to_time(stamp_ns)
    return msg


def describe(profile):
    """Short text of the reliability and durability of a QoS profile."""
    reliability = 'reliable' if profile.reliability == ReliabilityPolicy.RELIABLE \
        else 'best effort'
    durability = 'transient local' if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL \
        else 'volatile'
    return f'{reliability}, {durability}'


class IncompatibleQoS:
    """
    Report publishers a subscription refuses because of their QoS.

    Parameters
    ----------
    node : rclpy.node.Node
        Logs the report (error level).
    topic : str
        The subscribed topic (for the text).
    requested : rclpy.qos.QoSProfile
        What the subscription requests.
    why : str
        Why this mode requests it (for the text).
    on_report : callable(str)
        Receives the text (the node puts it on ``/diagnostics``).

    """

    def __init__(self, node, topic, requested, why, on_report):
        self.node, self.topic, self.requested = node, topic, requested
        self.why, self.on_report = why, on_report
        self.refused = 0       # publishers refused so far (DDS total count)
        self.text = None       # the newest report

    def callbacks(self):
        """``event_callbacks`` argument of ``create_subscription``."""
        return SubscriptionEventCallbacks(incompatible_qos=self._on_event)

    def _on_event(self, info):
        if info.total_count <= self.refused:   # (the change is not always filled in)
            return
        self.refused = int(info.total_count)
        policy = qos_policy_name_from_kind(info.last_policy_kind)
        self.text = (f'{self.topic}: refused {self.refused} publisher(s) with incompatible QoS '
                     f'({policy}); this node requests {describe(self.requested)} '
                     f'because {self.why}')
        self.node.get_logger().error(self.text)
        self.on_report(self.text)


class QoSReports:
    """
    The QoS refusals of one node's subscriptions, for its logs and ``/diagnostics``.

    Parameters
    ----------
    node : rclpy.node.Node
        The subscribing node.
    status_name, hardware_id : str
        ``DiagnosticStatus`` name and hardware id of the refusal report.
    on_change : callable()
        Called after a new refusal (the node publishes its diagnostics at once).

    """

    def __init__(self, node, status_name, hardware_id, on_change):
        self.node, self.name, self.hardware_id = node, status_name, hardware_id
        self.on_change = on_change
        self.texts = {}      # topic -> newest report
        self.noted = set()   # requests already announced at start-up

    def subscription_kwargs(self, request, topic=None):
        """
        ``qos_profile`` and ``event_callbacks`` of a subscription for ``request``.

        ``request`` is a :class:`wmr_formation_ros.interface.contract.Request`, ``topic`` the
        name subscribed (default: the request's topic).  When the request does not
        accept every publisher the node says so at start-up (info, once per request).
        """
        from . import qos
        profile = qos.profile(request.qos)
        topic = self.node.resolve_topic_name(topic or request.topic.name)
        report = IncompatibleQoS(self.node, topic, profile, request.why,
                                 lambda text: self._refused(topic, text))
        if not request.accepts_any and request.topic.name not in self.noted:
            self.noted.add(request.topic.name)
            self.node.get_logger().info(
                f'{topic}: requesting {describe(profile)} because {request.why}; publishers '
                'offering less are refused and reported on /diagnostics')
        return {'qos_profile': profile, 'event_callbacks': report.callbacks()}

    def _refused(self, topic, text):
        self.texts[topic] = text
        self.on_change()

    def status(self):
        """Return one ERROR ``DiagnosticStatus`` of every refusal so far, or None."""
        if not self.texts:
            return None
        return DiagnosticStatus(level=bytes([ERROR]), name=self.name,
                                hardware_id=self.hardware_id,
                                message='; '.join(self.texts.values()))
