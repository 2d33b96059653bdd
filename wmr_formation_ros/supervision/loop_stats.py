"""
The real-time simulator's loop statistics (``stats_path``), ROS-free (issue #20).

Per robot: the latency from a pose's publication to the answering command, and the
control periods in which no command arrived before the next pose (BENCHMARKS.md).
"""

import json
import time


class LoopStats:
    """Realtime loop latency and missed control periods per robot (``stats_path``)."""

    def __init__(self, n, skip_s):
        self.start = None               # steady ns when every robot had answered once
        self.seen = set()
        self.skip_ns = int(skip_s * 1e9)
        self.sent = [None] * n          # steady ns of robot i's newest pose publication
        self.answered = [True] * n      # a voltage arrived since that publication
        self.latency = [[] for _ in range(n)]
        self.missed = [0] * n
        self.periods = 0
        self.ticks = []

    def _counting(self, now):
        return self.start is not None and now - self.start >= self.skip_ns

    def tick(self):
        """Close the previous control period of every robot (a new one starts)."""
        now = time.monotonic_ns()
        if self._counting(now):
            if self.sent[0] is not None:
                self.periods += 1
                for i, ok in enumerate(self.answered):
                    if not ok:
                        self.missed[i] += 1
            self.ticks.append(now)

    def published(self, i):
        """Note that robot ``i``'s pose is about to be published."""
        self.sent[i] = time.monotonic_ns()
        self.answered[i] = False

    def answer(self, i):
        """Count a valid voltage message of robot ``i`` (the first after its pose)."""
        if self.answered[i] or self.sent[i] is None:
            return
        now = time.monotonic_ns()
        self.answered[i] = True
        if self.start is None:
            self.seen.add(i)
            if len(self.seen) == len(self.answered):
                self.start = now
        if self._counting(self.sent[i]):
            self.latency[i].append(now - self.sent[i])

    def save(self, path, robots):
        """Write the statistics as JSON (latencies in microseconds)."""
        data = {'robots': list(robots), 'periods': self.periods,
                'missed': dict(zip(robots, self.missed)),
                'latency_us': {r: [x / 1e3 for x in lat] for r, lat in
                               zip(robots, self.latency)},
                'tick_period_us': [(b - a) / 1e3 for a, b in zip(self.ticks, self.ticks[1:])]}
        with open(path, 'w') as stream:
            json.dump(data, stream)
