"""
Message conversions of the hot path (issue #21): reused messages and scalar checks.

The nodes refill one message per publisher instead of building one per control period,
and check poses, quaternions and voltages with scalar arithmetic.  Each must give
exactly what a fresh message and the numpy formulas give, and reject what they rejected.
"""

import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from wmr_formation_ros.core.geometry import quaternion_to_yaw, yaw_to_quaternion
from wmr_formation_ros.core.leader import Reference
from wmr_formation_ros.ros.conversions import (msg_to_pose, msg_to_reference, msg_to_voltages,
                                               pose_to_msg, reference_to_msg, voltages_to_msg)
from wmr_formation_ros.supervision import validation as check


def _reference(rng, t):
    return Reference(t, rng.uniform(-5, 5, 3), rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3))


def test_a_refilled_reference_message_equals_a_new_one():
    rng = np.random.default_rng(1)
    reused = None
    for k in range(50):
        ref, stamp = _reference(rng, 0.02 * k), 1_700_000_000_000_000_000 + k * 20_000_000
        leader_ns = None if k % 7 == 0 else k * 20_000_000
        fresh = reference_to_msg(ref, stamp, 'world', leader_ns)
        reused_before = reused
        reused = reference_to_msg(ref, stamp, 'world', leader_ns, reused)
        assert reused_before is None or reused is reused_before   # the same object
        assert reused == fresh   # every field (rosidl messages compare by value)
        assert deserialize_message(serialize_message(reused), type(fresh)) == fresh
        parsed = msg_to_reference(reused)
        assert parsed[0] == stamp and parsed[1] == 'world'
        np.testing.assert_array_equal(parsed[2].p_dot, ref.p_dot)


def test_a_refilled_voltage_message_equals_a_new_one():
    msg = None
    for u in ([1.5, -2.0], np.array([24.0, -0.0]), (3, 4)):
        fresh = voltages_to_msg(u)
        msg = voltages_to_msg(u, msg if msg is not None else type(fresh)())
        assert msg == fresh
        assert deserialize_message(serialize_message(msg), type(fresh)) == fresh
        np.testing.assert_array_equal(msg_to_voltages(msg), np.asarray(u, dtype=float))


def test_scalar_yaw_equals_the_numpy_formula_bit_for_bit():
    rng = np.random.default_rng(2)
    for yaw in rng.uniform(-10, 10, 20000):
        q = yaw_to_quaternion(yaw)
        assert check.yaw_of(q.tolist(), 1e-3, 'pose') == float(quaternion_to_yaw(q))
    msg = pose_to_msg((1.0, 2.0, 0.7), 5, 'world')
    q = msg.pose.orientation
    assert (q.x, q.y, q.z, q.w) == tuple(float(c) for c in yaw_to_quaternion(0.7))


@pytest.mark.parametrize('q, reason', [
    ([0.0, 0.0, math.nan, 1.0], 'non-finite orientation'),
    ([0.0, 0.0, math.inf, 1.0], 'non-finite orientation'),
    ([0.0, 0.0, 0.0, 1.1], 'not a unit quaternion'),
])
def test_scalar_yaw_rejects_what_it_rejected(q, reason):
    with pytest.raises(ValueError, match=reason):
        check.yaw_of(q, 1e-3, 'pose')


@pytest.mark.parametrize('values, reason', [
    ([math.nan, 0.0, 0.0], r'non-finite value \[nan, 0.0, 0.0\]'),
    ([0.0, -math.inf, 0.0], 'non-finite value'),
    ([2e6, 0.0, 0.0], r'implausible value \[2000000.0, 0.0, 0.0\] \(beyond 1e\+06 m\)'),
])
def test_positions_are_rejected_with_their_reason(values, reason):
    with pytest.raises(ValueError, match=reason):
        check.position_of(values, 'pose position')
    msg = pose_to_msg((0.0, 0.0, 0.0), 1, 'world')
    msg.pose.position.x, msg.pose.position.y = values[0], values[1]
    with pytest.raises(ValueError, match='pose position: '):
        msg_to_pose(msg)


def test_clamped_voltages_equal_the_numpy_clamp():
    rng = np.random.default_rng(3)
    for _ in range(2000):
        u = rng.normal(0.0, 30.0, 2)
        u[rng.random(2) < 0.1] = rng.choice([math.nan, math.inf, -math.inf, -0.0])
        limit = rng.uniform(1.0, 30.0)
        expected = np.minimum(np.maximum(np.where(np.isfinite(u), u, 0.0), -limit), limit)
        got = check.clamp_voltages(u, limit)
        np.testing.assert_array_equal(got, expected)
        assert np.array_equal(np.signbit(got), np.signbit(expected))
    assert check.check_voltage_command([1.0, math.nan]) == 'non-finite value [1.0, nan]'
