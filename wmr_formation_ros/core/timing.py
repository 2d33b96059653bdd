"""
Integer-nanosecond time base shared by the offline loop and the ROS nodes.

Stamps are integers in nanoseconds (as ``builtin_interfaces/Time``); every time
step is computed as a difference of stamps, so an offline run and a lockstep ROS
run see bit-identical ``dt`` values.
"""

NS_PER_S = 1_000_000_000


def to_ns(seconds):
    """Seconds to integer nanoseconds (rounded)."""
    return int(round(float(seconds) * NS_PER_S))


def to_s(ns):
    """Integer nanoseconds to seconds."""
    return ns * 1e-9


def step_seconds(ns_now, ns_before):
    """Time step between two stamps, in seconds."""
    return (ns_now - ns_before) * 1e-9


def stamp_ns(sec, nanosec):
    """``builtin_interfaces/Time`` fields ``sec``, ``nanosec`` to integer nanoseconds."""
    return int(sec) * NS_PER_S + int(nanosec)
