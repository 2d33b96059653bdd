"""Planar geometry helpers: yaw <-> quaternion, angle wrapping, unwrapping."""

import numpy as np


def yaw_to_quaternion(yaw):
    """Return ``(x, y, z, w)`` of a rotation by ``yaw`` about z (arrays broadcast)."""
    half = 0.5 * np.asarray(yaw, dtype=float)
    zeros = np.zeros_like(half)
    return np.stack([zeros, zeros, np.sin(half), np.cos(half)], axis=-1)


def quaternion_to_yaw(q):
    """Yaw of quaternion(s) ``(x, y, z, w)``, in (-pi, pi] (REP 103)."""
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_roundtrip_yaw(yaw):
    """
    Yaw as it arrives after encoding in a ``geometry_msgs/Quaternion``.

    Same operations as ``quaternion_to_yaw(yaw_to_quaternion(yaw))`` with the zero
    ``x``, ``y`` components written out, so the result is bit-identical.
    """
    half = 0.5 * np.asarray(yaw, dtype=float)
    z, w = np.sin(half), np.cos(half)
    return np.arctan2(2.0 * (w * z + 0.0), 1.0 - 2.0 * (0.0 + z * z))


def wrap_angle(angle):
    """Wrap to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def unwrap_towards(previous, wrapped):
    """Continuous angle nearest to ``previous`` that equals ``wrapped`` modulo 2 pi."""
    return previous + wrap_angle(np.asarray(wrapped) - previous)
