"""
Arming, the voltage ramp and the smooth re-approach of a follower; no ROS import.

A follower on real robots starts *disarmed*: it checks its inputs as usual but
answers every pose with zero voltages until it is armed (``~/arm``, issue #14).
Arming is refused until the follower is *ready* (its newest pose and the leader
reference passed every check).  After arming:

* the **voltage ramp** (:meth:`Arming.authority`): the voltage limit grows linearly
  from 0 to ``voltage_limit`` over ``arm_ramp_time`` s of pose stamps, counted from
  the first controlled pose;
* the **re-approach** (:class:`Reapproach`): the reference the controller tracks
  starts at the follower's own output ``z = h(p)`` (eq. (9)) and moves to the leader
  reference along a quintic ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` (zero velocity
  and acceleration at both ends) in ``1.875 |offset| / reapproach_speed`` s, so the
  extra speed it asks for never exceeds ``reapproach_speed``.

The same re-approach follows every jump of the reference or the robot: a leader
reference that moves by more than ``reference_jump`` from the extrapolation of the
previous one (``~/reset`` of the leader), a reference stamp gap longer than
``reference_timeout``, a new reference time line, and a restart after a time-out.
A follower armed at start (``arm_on_start``, simulation) has full authority and no
re-approach at its first pose, so simulated runs keep the paper's transient.
"""

from dataclasses import dataclass

import numpy as np

from ..core.formation import output
from ..core.leader import Reference
from ..core.timing import to_ns, to_s

PEAK_RATE = 1.875   # max of s'(tau) of the quintic smoothstep (at tau = 1/2)


def smoothstep(tau):
    """Quintic ``s(tau)`` and its first two derivatives for ``tau`` in [0, 1]."""
    tau = min(max(float(tau), 0.0), 1.0)
    s = tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau ** 2)
    ds = 30.0 * tau ** 2 * (1.0 - tau) ** 2
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
    return s, ds, dds


@dataclass(frozen=True)
class Reapproach:
    """
    A fading offset added to the leader reference after a jump.

    Parameters
    ----------
    offset : numpy.ndarray, shape (2,)
        m, follower output minus leader reference at ``t0_ns``.
    t0_ns : int
        Pose stamp at which it starts, ns.
    duration_ns : int
        Its length, ns (> 0).

    """

    offset: np.ndarray
    t0_ns: int
    duration_ns: int

    @classmethod
    def plan(cls, pose, rho, theta, ref, stamp_ns, speed, min_ns):
        """
        Plan the re-approach from the follower's output to ``ref`` (None if negligible).

        ``pose`` (3,) measured pose, ``rho`` m / ``theta`` rad the formation vector,
        ``ref`` the :class:`~wmr_formation_ros.core.leader.Reference` at ``stamp_ns``,
        ``speed`` m/s the largest extra speed, ``min_ns`` the shortest re-approach
        worth planning (one control period).
        """
        offset = output(np.asarray(pose, dtype=float), rho, theta) - ref.z
        distance = float(np.hypot(*offset))
        if not np.isfinite(speed) or speed <= 0.0:
            return None
        duration = to_ns(PEAK_RATE * distance / speed)
        if duration < min_ns:
            return None
        return cls(offset, int(stamp_ns), duration)

    def done(self, stamp_ns):
        """Whether the re-approach is over at ``stamp_ns``."""
        return stamp_ns - self.t0_ns >= self.duration_ns

    def apply(self, ref, stamp_ns):
        """Return ``ref`` (at ``stamp_ns``) with the remaining offset and its derivatives."""
        T = to_s(self.duration_ns)
        s, ds, dds = smoothstep(to_s(stamp_ns - self.t0_ns) / T)
        p, p_dot, p_ddot = ref.p.copy(), ref.p_dot.copy(), ref.p_ddot.copy()
        p[:2] += (1.0 - s) * self.offset
        p_dot[:2] -= ds / T * self.offset
        p_ddot[:2] -= dds / T ** 2 * self.offset
        return Reference(ref.t, p, p_dot, p_ddot)


@dataclass(frozen=True)
class ArmAnswer:
    """The answer to an arm or disarm request."""

    success: bool
    message: str
    reset_controller: bool = False   # a fault was cleared: start the controller afresh


class Arming:
    """
    The voltage ramp and the pending re-approach of one follower.

    Whether it is armed is the supervisor's state (:mod:`.follower_state`); a follower
    armed at start (``arm_on_start``) has full authority and no re-approach at its first
    pose, since neither is pending until :meth:`arm` or :meth:`resume`.

    Parameters
    ----------
    ramp_ns : int
        Length of the voltage ramp after arming, ns (0: none).

    """

    def __init__(self, ramp_ns):
        self.ramp_ns = int(ramp_ns)
        self.ramp_start_ns = None   # stamp of the first controlled pose after ~/arm
        self.ramping = False
        self.pending = None         # why a re-approach starts at the next controlled pose
        self.reapproach = None      # the current Reapproach

    def arm(self):
        """Arm: ramp from the next controlled pose, re-approach from where the robot is."""
        self.ramping = self.ramp_ns > 0
        self.ramp_start_ns = None
        self.pending = 'arming'

    def disarm(self):
        """Disarm: no ramp, no re-approach in progress (zero voltages until armed again)."""
        self.ramping = False
        self.reapproach = None

    def resume(self, reason):
        """Resume after a short fail-safe: the voltage ramp again and a re-approach."""
        self.ramping = self.ramp_ns > 0
        self.ramp_start_ns = None
        self.pending = reason

    def jumped(self, reason):
        """Record a jump of the reference or the robot: re-approach at the next pose."""
        self.pending = reason

    def authority(self, stamp_ns):
        """Fraction of ``voltage_limit`` allowed at ``stamp_ns`` (1 after the ramp)."""
        if not self.ramping:
            return 1.0
        if self.ramp_start_ns is None:
            self.ramp_start_ns = stamp_ns
        fraction = (stamp_ns - self.ramp_start_ns) / self.ramp_ns
        if fraction >= 1.0:
            self.ramping = False
            return 1.0
        return max(0.0, fraction)

    def reference(self, ref, stamp_ns, pose, rho, theta, speed, min_ns):
        """
        Return the reference to control with at ``stamp_ns``: ``ref`` or its re-approach.

        Returns ``(reference, started)``; ``started`` names the reason when a
        re-approach begins at this pose.
        """
        started = None
        if self.pending is not None:
            started, self.pending = self.pending, None
            self.reapproach = Reapproach.plan(pose, rho, theta, ref, stamp_ns, speed, min_ns)
            if self.reapproach is None:
                started = None
        if self.reapproach is None:
            return ref, started
        if self.reapproach.done(stamp_ns):
            self.reapproach = None
            return ref, started
        return self.reapproach.apply(ref, stamp_ns), started
