"""
Quality-of-service profiles of the topic contract (docs/hardware.md).

Poses are sensor data (best effort, the newest matters).  Voltages and ground
truth are reliable.  The leader reference and ``/clock`` are reliable and
*transient local* (latched): a subscriber that matches late still receives the
newest samples, which removes the start-up race of a lockstep run.  Their
publishers keep 10 samples so that a briefly lagging reliable reader (a
recorder) does not lose any (with depth 1 the writer overwrites unacknowledged
samples).
A publisher of ``/leader/reference`` must therefore offer transient local.
"""

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, qos_profile_sensor_data, QoSProfile,
                       ReliabilityPolicy)

POSE = qos_profile_sensor_data


def _reliable(depth, latched=False):
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                  else DurabilityPolicy.VOLATILE))


VOLTAGES = _reliable(10)
GROUND_TRUTH = _reliable(10)
REFERENCE_PUB = _reliable(10, latched=True)
REFERENCE_SUB = _reliable(10, latched=True)
CLOCK_PUB = _reliable(10, latched=True)
CLOCK_SUB = _reliable(10, latched=True)
