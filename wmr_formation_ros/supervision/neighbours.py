"""
What a follower does with its neighbours' poses (the safety filter's input), ROS-free.

A follower with ``safety.enabled`` hears the contract pose of every robot named in
``safety.neighbours`` (issue #22).  :class:`Neighbours` keeps one tracker per neighbour
(:class:`~wmr_formation_ros.core.safety.NeighbourTracks`, the kernel's
``track_neighbour`` on the neighbour's protected point) and decides, for each own pose,
whether the filter may run and with which tracked neighbours.  The rules (the same as
for the follower's own pose, docs/running_nodes.md, "Neighbours"):

* a neighbour pose that cannot be converted (NaN/Inf, not a unit quaternion), is in
  another frame than ``world_frame`` or stamped too far in the future is *rejected*:
  counted (:attr:`Neighbours.counts`), logged once per burst and then throttled, and
  the neighbour is unknown until a good pose arrives; a pose whose stamp repeats or
  goes backwards is dropped and counted, as the own pose is;
* a neighbour whose newest accepted pose is older than ``pose_timeout`` at the own
  pose's stamp is *stale* (unknown too);
* an unknown neighbour whose last known protected point lies within ``safety.range``
  of the follower's own makes it fail safe (zero voltages, the reason names it): the
  follower does not drive blind next to a robot it cannot see; an unknown neighbour
  farther away is left out of the filter;
* a neighbour never heard of (no accepted pose yet) blocks control: the follower
  answers with zero voltages, reports ``waiting: ... neighbour <name>`` and cannot be
  armed until every neighbour was heard once;
* lockstep (:meth:`Neighbours.ready`): a pose waits until every neighbour's pose of at
  least its stamp arrived (rejected ones count), so every step sees the same
  neighbours whatever the order of the deliveries (the simulator re-sends every
  robot's pose while an answer is late, so a lost one arrives).

Stamps are integer nanoseconds; the trackers run on seconds.
"""

from dataclasses import dataclass
import math

import numpy as np

from . import log_lines
from .validation import BurstLog, frame_error, stamp_error
from ..core.safety import NeighbourTracks
from ..core.timing import to_s

THROTTLE_S = 5.0   # a continuing burst of rejections is reported again after this


@dataclass(frozen=True)
class NeighbourGate:
    """The neighbours' verdict on one own pose (see :meth:`Neighbours.check`)."""

    waiting: str = None     # a neighbour never heard of: zero voltages, not ready
    failsafe: str = None    # a near neighbour is unknown: fail safe with this reason
    points: np.ndarray = None   # (M, 4) tracked (c, c_dot) at the pose stamp; NaN rows: left out
    unknown: tuple = ()     # names of the neighbours left out (unknown and far)


class Neighbours:
    """
    The neighbours of one follower (see the module documentation).

    Parameters
    ----------
    names : sequence of str
        The neighbours (robot names = namespaces), in the order of the filter's rows.
    options : wmr_formation_ros.core.safety.SafetyOptions
        ``lookahead``, the tracker gains and ``range`` are used.
    world_frame : str
        ``frame_id`` required on their poses.
    timeout_ns : int
        A neighbour pose older than this at the own pose's stamp is stale
        (the follower's ``pose_timeout``).
    max_future_ns : int
        A stamp this far ahead of the node clock is rejected (``max_future_stamp``).

    """

    def __init__(self, names, options, world_frame, timeout_ns, max_future_ns):
        self.names = tuple(str(n) for n in names)
        self.index = {name: j for j, name in enumerate(self.names)}
        self.options = options
        self.world_frame = world_frame
        self.timeout_ns = int(timeout_ns)
        self.max_future_ns = int(max_future_ns)
        m = len(self.names)
        self.tracks = NeighbourTracks(m, options)
        self.accepted_ns = [None] * m   # stamp of the newest accepted pose
        self.newest_ns = [None] * m     # stamp of the newest message (accepted or rejected)
        self.error = [None] * m         # why the newest message was rejected, None if good
        self.logs_by = [BurstLog(THROTTLE_S) for _ in range(m)]
        self.counts = {'rejected': 0, 'repeated': 0, 'out_of_order': 0, 'stale': 0}
        self.was_stale = [False] * m
        self.logs = []
        self._out = np.full((m, 4), np.nan)

    def __len__(self):
        """Return the number of neighbours."""
        return len(self.names)

    def take_logs(self):
        """Return and forget the collected :class:`~.log_lines.LogLine` values."""
        logs, self.logs = self.logs, []
        return logs

    # -- inputs --------------------------------------------------------------
    def on_pose(self, name, stamp_ns, frame, pose, now_ns, steady_ns, error=None):
        """
        Take neighbour ``name``'s pose (``error``: it could not be converted).

        Returns whether it was accepted (folded into the neighbour's tracker).
        """
        j = self.index[name]
        if error is not None:   # the message could not be converted
            error = f'neighbour {name} {error}'
        else:
            error = frame_error(frame, self.world_frame, f'neighbour {name} pose') \
                or stamp_error(stamp_ns, None, now_ns, self.max_future_ns,
                               f'neighbour {name} pose')
        if stamp_ns is not None and (self.newest_ns[j] is None or stamp_ns > self.newest_ns[j]):
            self.newest_ns[j] = int(stamp_ns)
        if error is not None:
            self.error[j] = error
            self.counts['rejected'] += 1
            if self.logs_by[j].reject(steady_ns):
                self.logs.append(log_lines.warning(f'neighbour pose rejected: {error}'))
            return False
        last = self.accepted_ns[j]
        if last is not None and stamp_ns <= last:
            self.counts['repeated' if stamp_ns == last else 'out_of_order'] += 1
            return False
        if last is not None and stamp_ns - last > self.timeout_ns:
            self.tracks.forget(j)   # after a gap the tracker restarts (no velocity from it)
        self.tracks.update(j, float(pose[0]), float(pose[1]), float(pose[2]), to_s(stamp_ns))
        self.accepted_ns[j] = int(stamp_ns)
        if self.error[j] is not None or self.was_stale[j]:
            self.logs.append(log_lines.info(f'neighbour {name}: valid poses again'))
        self.error[j] = None
        self.was_stale[j] = False
        self.logs_by[j].accept()
        return True

    # -- decisions -----------------------------------------------------------
    def ready(self, stamp_ns):
        """Lockstep: whether every neighbour's message of at least ``stamp_ns`` arrived."""
        return all(s is not None and s >= stamp_ns for s in self.newest_ns)

    def unknown_reason(self, j, stamp_ns):
        """
        Return ``(kind, text)``: why neighbour ``j`` is unknown at ``stamp_ns``, else None.

        ``kind`` is ``'rejected'`` (its newest pose was rejected) or ``'stale'``.
        """
        if self.error[j] is not None:
            return 'rejected', f'its newest pose was rejected ({self.error[j]})'
        age = stamp_ns - self.accepted_ns[j]
        if age > self.timeout_ns:
            return 'stale', (f'its newest pose is stale ({to_s(age):.3f} s older than this '
                             f'pose, pose_timeout {to_s(self.timeout_ns):g} s)')
        return None

    def check(self, stamp_ns, pose):
        """
        Decide on the own pose ``pose`` (3,) at ``stamp_ns``: a :class:`NeighbourGate`.

        ``points`` holds every known neighbour's track extrapolated to ``stamp_ns``
        (rows of unknown, far neighbours are NaN: the filter leaves them out).
        """
        never = [n for j, n in enumerate(self.names) if self.accepted_ns[j] is None]
        if never:
            rejected = [n for n in never if self.error[self.index[n]] is not None]
            why = f' (rejected: {self.error[self.index[rejected[0]]]})' if rejected else ''
            word = 'neighbour' if len(never) == 1 else 'neighbours'
            return NeighbourGate(waiting=f'no pose of {word} {", ".join(never)} yet{why}')
        o = self.options
        own = (pose[0] + o.lookahead * math.cos(pose[2]),
               pose[1] + o.lookahead * math.sin(pose[2]))
        points = self.tracks.predicted(to_s(stamp_ns), self._out)
        unknown = []
        for j, name in enumerate(self.names):
            unknown_as = self.unknown_reason(j, stamp_ns)
            if unknown_as is None:
                continue
            kind, why = unknown_as
            if kind == 'stale' and not self.was_stale[j]:
                self.was_stale[j] = True
                self.counts['stale'] += 1
                self.logs.append(log_lines.warning(f'neighbour {name}: {why}'))
            last = self.tracks.points[j]
            distance = math.hypot(last[0] - own[0], last[1] - own[1])
            if not distance > o.neighbour_range:   # NaN (never tracked) counts as near
                return NeighbourGate(failsafe=(
                    f'neighbour {name} unknown within safety.range ({distance:.2f} m <= '
                    f'{o.neighbour_range:g} m): {why}'))
            points[j] = np.nan
            unknown.append(name)
        return NeighbourGate(points=points.copy(), unknown=tuple(unknown))

    def summary(self, stamp_ns):
        """``{name: 'ok' | 'waiting' | 'rejected' | 'stale'}`` at ``stamp_ns`` (diagnostics)."""
        out = {}
        for j, name in enumerate(self.names):
            if self.accepted_ns[j] is None:
                out[name] = 'waiting'
            elif self.error[j] is not None:
                out[name] = 'rejected'
            elif stamp_ns is not None and stamp_ns - self.accepted_ns[j] > self.timeout_ns:
                out[name] = 'stale'
            else:
                out[name] = 'ok'
        return out
