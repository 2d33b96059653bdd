"""
The virtual leader's time, ROS-free: start, pause, reset, and lockstep's one step ahead.

Real time (:meth:`LeaderClock.time`): leader time is the node-clock time since the
(last) start, excluding paused time; before the start and while paused it stands
still.  Lockstep: the leader's time is the newest ``/clock`` tick (:meth:`tick`), and
on tick ``t_k`` the leader publishes ``reference(t_{k+1})`` (``t_{k+1} = t_k +
control_period``), the first tick (or a clock jump) also ``reference(t_k)``, each stamp
once: a follower already holds the next step's reference when its pose arrives, which
takes the leader off the critical path of a step (docs/running_nodes.md).  Times are
integer nanoseconds.
"""


class LeaderClock:
    """
    Leader time of one virtual leader (see the module documentation).

    Parameters
    ----------
    lockstep : bool
        The leader follows ``/clock``.
    period_ns : int
        Control period, ns (lockstep's step ahead).

    """

    def __init__(self, lockstep, period_ns):
        self.lockstep = bool(lockstep)
        self.period_ns = int(period_ns)
        self.offset_ns = 0         # leader time accumulated before the last (re)start
        self.resume_ns = None      # node time of the last start; None: not running
        self.last_clock_ns = None  # lockstep: newest /clock tick
        self.published_ns = None   # lockstep: stamp of the newest reference published

    @property
    def running(self):
        """Whether the leader moves (always in lockstep, where /clock drives it)."""
        return self.lockstep or self.resume_ns is not None

    def time(self, now_ns):
        """Leader time at node time ``now_ns``, ns (lockstep: the newest tick)."""
        if self.lockstep:
            return self.last_clock_ns or 0
        if self.resume_ns is None:
            return self.offset_ns
        return self.offset_ns + max(0, int(now_ns) - self.resume_ns)

    def start(self, now_ns):
        """Start (or resume) at ``now_ns``; False if it was running already."""
        if self.resume_ns is not None:
            return False
        self.resume_ns = int(now_ns)
        return True

    def pause(self, now_ns):
        """Pause at ``now_ns`` (the time stands still); False if it was not running."""
        if self.resume_ns is None:
            return False
        self.offset_ns = self.time(now_ns)
        self.resume_ns = None
        return True

    def reset(self):
        """Rewind to t = 0, paused."""
        self.offset_ns, self.resume_ns = 0, None

    def tick(self, stamp_ns):
        """
        Lockstep: take the ``/clock`` tick ``stamp_ns``; return the stamps to publish.

        Nothing for a tick that repeats or goes back; else ``t_{k+1}`` (and ``t_k``
        on the first tick or after a jump), each stamp at most once, in order.
        """
        stamp_ns = int(stamp_ns)
        if self.last_clock_ns is not None and stamp_ns <= self.last_clock_ns:
            return []
        self.last_clock_ns = stamp_ns
        due = []
        if self.published_ns is None or self.published_ns < stamp_ns:
            due.append(stamp_ns)   # first tick (or a clock jump): t_k itself
        due.append(stamp_ns + self.period_ns)
        due = [s for s in due if self.published_ns is None or s > self.published_ns]
        if due:
            self.published_ns = due[-1]
        return due
