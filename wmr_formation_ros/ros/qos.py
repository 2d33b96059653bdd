"""
rclpy quality-of-service profiles of the topic contract (:mod:`..interface.contract`).

The contract holds the profiles ROS-free (:class:`~wmr_formation_ros.interface.contract.QoS`);
:func:`profile` turns one into an rclpy ``QoSProfile``.  The constants below are
what the nodes pass to ``create_publisher``/``create_subscription``.
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..interface import contract


def profile(qos):
    """Return the rclpy ``QoSProfile`` of a contract :class:`~..interface.contract.QoS`."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(qos.depth),
                      reliability=(ReliabilityPolicy.RELIABLE if qos.reliable
                                   else ReliabilityPolicy.BEST_EFFORT),
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if qos.transient_local
                                  else DurabilityPolicy.VOLATILE))


def requested(topic, lockstep=False):
    """Return the rclpy profile a node requests on ``topic`` (:func:`.contract.requested`)."""
    return profile(contract.requested(topic, lockstep).qos)


def of(topic):
    """Return the rclpy profile offered on a contract topic (:class:`.contract.Topic`)."""
    return profile(topic.qos)


POSE = of(contract.POSE)
VOLTAGES = of(contract.WHEEL_VOLTAGES)
CONTROLLER_STATE = of(contract.CONTROLLER_STATE)
GROUND_TRUTH = of(contract.GROUND_TRUTH)
REFERENCE_PUB = REFERENCE_SUB = of(contract.REFERENCE)
CLOCK_PUB = CLOCK_SUB = of(contract.CLOCK)
DIAGNOSTICS = of(contract.DIAGNOSTICS)
MARKERS = of(contract.MARKERS)
