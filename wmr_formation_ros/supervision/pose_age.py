"""
Age of the poses a follower receives: its node clock minus the pose stamp.  No ROS import.

On one machine the age is the transport latency (a few ms).  Between machines it also
holds the offset between their clocks: a pose source whose clock runs 50 ms behind the
follower's shows ages near +50 ms, one 50 ms ahead near -50 ms (the stamps look like
the future).  :class:`PoseAges` keeps the ages of the last second for the follower's
``/diagnostics`` (median and maximum) and says when the median is farther from zero
than ``max_pose_age``.
"""

from collections import deque

import numpy as np

from ..core.timing import NS_PER_S


class PoseAges:
    """
    Ages of the poses received over a sliding window.

    Parameters
    ----------
    window_ns : int
        ns of receipt time the statistics cover (default one second).

    """

    def __init__(self, window_ns=NS_PER_S):
        self.window_ns = int(window_ns)
        self.samples = deque()   # (receipt ns, age ns)

    def add(self, now_ns, stamp_ns):
        """Record a pose stamped ``stamp_ns`` received at ``now_ns`` (node clock)."""
        self.samples.append((int(now_ns), int(now_ns) - int(stamp_ns)))
        self._forget(now_ns)

    def _forget(self, now_ns):
        while self.samples and now_ns - self.samples[0][0] > self.window_ns:
            self.samples.popleft()

    def summary(self, now_ns):
        """Return ``(p50_ns, max_ns)`` of the ages in the window, or None if empty."""
        self._forget(now_ns)
        if not self.samples:
            return None
        ages = np.fromiter((a for _t, a in self.samples), dtype=np.int64)
        return int(np.median(ages)), int(ages.max())

    def warning(self, now_ns, limit_ns):
        """Text of a warning when ``|p50| > limit_ns``, else None."""
        summary = self.summary(now_ns)
        if summary is None or abs(summary[0]) <= limit_ns:
            return None
        p50 = summary[0] / 1e6
        side = 'behind' if p50 > 0 else 'ahead of'
        return (f'pose age p50 {p50:+.1f} ms exceeds max_pose_age {limit_ns / 1e6:g} ms: the '
                f"pose stamps run {abs(p50):.1f} ms {side} this node's clock (clock offset "
                'between machines? synchronise them, e.g. with chrony)')
