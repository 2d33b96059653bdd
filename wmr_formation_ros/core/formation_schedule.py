"""
Smooth runtime change of a formation vector ``q = (rho, theta)`` (Assumption 2).

A new target is reached by a quintic polynomial in time that starts from the
current ``q``, ``q_dot``, ``q_ddot`` (so a change in the middle of another one is
still C2-continuous) and ends at rest on the target after ``duration`` seconds.
From rest to rest it is the minimum-jerk profile: monotonic, with
``max |q_dot| = 1.875 |dq| / T`` and ``max |q_ddot| = 5.774 |dq| / T^2``
(:func:`peak_rates`), so ``q_dot`` and ``q_ddot`` stay bounded as the analysis
requires.  :meth:`FormationSchedule.sample` gives what the controllers need:
``rho``, ``theta`` and ``formation_rates = (rho_dot, theta_dot, rho_ddot,
theta_ddot)``; with no change pending the rates are exactly zero.
"""

import numpy as np

from .formation import validate_formation

PEAK_VELOCITY = 1.875            # max of d/ds (10 s^3 - 15 s^4 + 6 s^5)
PEAK_ACCELERATION = 10.0 / np.sqrt(3.0)   # max of its second derivative, 5.7735


def quintic(q0, v0, a0, q1, duration):
    """
    Coefficients ``c[0..5]`` (6, ...) of ``q(s) = sum c_k s^k`` on ``[0, duration]``.

    Boundary conditions: ``q(0) = q0``, ``q'(0) = v0``, ``q''(0) = a0``,
    ``q(T) = q1``, ``q'(T) = q''(T) = 0``.
    """
    q0, v0, a0, q1 = (np.asarray(x, dtype=float) for x in (q0, v0, a0, q1))
    T = float(duration)
    dq = q1 - q0
    c3 = (20.0 * dq - 12.0 * v0 * T - 3.0 * a0 * T ** 2) / (2.0 * T ** 3)
    c4 = (-30.0 * dq + 16.0 * v0 * T + 3.0 * a0 * T ** 2) / (2.0 * T ** 4)
    c5 = (12.0 * dq - 6.0 * v0 * T - a0 * T ** 2) / (2.0 * T ** 5)
    return np.stack(np.broadcast_arrays(q0, v0, 0.5 * a0, c3, c4, c5))


def evaluate(c, s):
    """Value, first and second derivative of the polynomial ``c`` at ``s``."""
    q = c[0] + s * (c[1] + s * (c[2] + s * (c[3] + s * (c[4] + s * c[5]))))
    dq = c[1] + s * (2.0 * c[2] + s * (3.0 * c[3] + s * (4.0 * c[4] + s * 5.0 * c[5])))
    ddq = 2.0 * c[2] + s * (6.0 * c[3] + s * (12.0 * c[4] + s * 20.0 * c[5]))
    return q, dq, ddq


def peak_rates(delta, duration):
    """Peak ``|q_dot|``, ``|q_ddot|`` of a rest-to-rest change by ``delta`` over ``duration``."""
    delta = np.abs(np.asarray(delta, dtype=float))
    return PEAK_VELOCITY * delta / duration, PEAK_ACCELERATION * delta / duration ** 2


class FormationSchedule:
    """The formation vector of one follower over time, with smooth changes."""

    def __init__(self, rho, theta):
        self.target = np.array([rho, theta], dtype=float)
        self.t0 = None
        self.duration = None
        self.coeffs = None

    @property
    def changing(self):
        """Return True while a transition is planned (until :meth:`sample` passes its end)."""
        return self.coeffs is not None

    def sample(self, t):
        """Return ``(q (2,), rates (4,))`` at time ``t`` (s): ``rates = (q_dot, q_ddot)``."""
        if self.coeffs is None:
            return self.target.copy(), np.zeros(4)
        s = t - self.t0
        if s >= self.duration:
            self.coeffs = None
            return self.target.copy(), np.zeros(4)
        s = max(s, 0.0)
        q, dq, ddq = evaluate(self.coeffs, s)
        return q, np.concatenate([dq, ddq])

    def plan(self, rho, theta, t, duration):
        """
        Return the coefficients of a change to ``(rho, theta)`` starting at ``t``.

        Does not change the schedule (see :meth:`apply`), so the path can be
        validated first (:meth:`path`).
        """
        if not duration > 0.0:
            raise ValueError(f"parameter 'formation.transition_time' must be positive, "
                             f'got {duration}')
        q, rates = self.sample(t)
        return quintic(q, rates[:2], rates[2:], [rho, theta], duration)

    @staticmethod
    def path(coeffs, duration, n=65):
        """``(rho, theta)`` at ``n`` times of a planned change (n, 2)."""
        s = np.linspace(0.0, duration, n)[:, None]
        return evaluate(coeffs, s)[0]

    def apply(self, coeffs, rho, theta, t, duration):
        """Start the planned change ``coeffs`` to ``(rho, theta)`` at time ``t``."""
        self.coeffs = np.asarray(coeffs, dtype=float)
        self.target = np.array([rho, theta], dtype=float)
        self.t0 = float(t)
        self.duration = float(duration)

    def jump(self, rho, theta):
        """Set the formation at once (nothing runs yet, or a restart)."""
        self.coeffs = None
        self.target = np.array([rho, theta], dtype=float)


CHANGE_KEYS = ('formation.changes.time', 'formation.changes.rho', 'formation.changes.theta')


class ScheduledChanges:
    """
    A follower's formation changes planned in advance (``formation.changes.*``).

    Change ``k`` starts at ``times[k]`` (s of leader time, ascending) towards
    ``(rho[k], theta[k])`` and follows :meth:`FormationSchedule.plan`'s quintic over
    ``duration`` (``formation.transition_time``), starting exactly at its time
    whatever the sample times are (a change in the middle of another starts from
    that one's state at its time).  :meth:`apply_due` installs every change whose
    time has come into a :class:`FormationSchedule`; the offline batch
    (:func:`sample_formation`) and the follower node call it before each
    :meth:`FormationSchedule.sample`, so both follow the same formation.
    """

    def __init__(self, times, rho, theta, duration):
        self.times = np.asarray(times, dtype=float).reshape(-1)
        self.rho = np.asarray(rho, dtype=float).reshape(-1)
        self.theta = np.asarray(theta, dtype=float).reshape(-1)
        self.duration = float(duration)
        if not (self.times.size == self.rho.size == self.theta.size):
            raise ValueError("parameters 'formation.changes.time', 'formation.changes.rho' and "
                             "'formation.changes.theta' must have the same length, got "
                             f'{self.times.size}, {self.rho.size}, {self.theta.size}')
        if not np.all(np.isfinite(self.times)) or np.any(np.diff(self.times) <= 0.0):
            raise ValueError("parameter 'formation.changes.time' must be finite and strictly "
                             f'ascending, got {self.times.tolist()}')
        if self.times.size:
            if not self.duration > 0.0:
                raise ValueError("parameter 'formation.transition_time' must be positive, "
                                 f'got {duration}')
            validate_formation(self.rho, self.theta)
        self.next = 0

    @classmethod
    def from_params(cls, view):
        """Read ``formation.changes.*`` and ``formation.transition_time`` of a follower view."""
        values = [view.get(key) or [] for key in CHANGE_KEYS]
        return cls(*values, float(view.get('formation.transition_time', 1.0)))

    def __len__(self):
        """Return the number of changes."""
        return int(self.times.size)

    def apply_due(self, schedule, t):
        """
        Start in ``schedule`` every change with ``time <= t`` not started yet; return them.

        Each starts at its own time (:meth:`FormationSchedule.plan` at ``times[k]``);
        the whole path of each is checked (``ValueError`` naming the change).
        """
        started = []
        while self.next < self.times.size and self.times[self.next] <= t:
            k = self.next
            self.next += 1
            t0, rho, theta = float(self.times[k]), float(self.rho[k]), float(self.theta[k])
            coeffs = schedule.plan(rho, theta, t0, self.duration)
            path = FormationSchedule.path(coeffs, self.duration)
            try:
                validate_formation(path[:, 0], path[:, 1])
            except ValueError as exc:
                raise ValueError(f'formation change {k} (at {t0:g} s) passes an unusable '
                                 f'formation: {exc}') from None
            schedule.apply(coeffs, rho, theta, t0, self.duration)
            started.append(k)
        return started

    def reset(self):
        """Forget which changes were started (a restarted leader time line)."""
        self.next = 0


def sample_formation(rho, theta, changes, times):
    """
    Return the formation of one follower at ``times`` (K,) ascending s: (K, 6).

    Columns ``rho, theta, rho_dot, theta_dot, rho_ddot, theta_ddot`` (the kernel's
    ``form`` row), from ``(rho, theta)`` at the start and the :class:`ScheduledChanges`
    ``changes`` (started as they fall due); without changes every row is
    ``(rho, theta, 0, 0, 0, 0)``.
    """
    times = np.asarray(times, dtype=float)
    out = np.zeros((times.size, 6))
    out[:, 0], out[:, 1] = rho, theta
    if not len(changes):
        return out
    changes.reset()
    schedule = FormationSchedule(rho, theta)
    ends = np.append(changes.times[1:], np.inf)
    for k in range(len(changes)):   # per change, what sampling at every time would give
        changes.apply_due(schedule, changes.times[k])
        seg = np.flatnonzero((times >= changes.times[k]) & (times < ends[k]))
        s = times[seg] - schedule.t0
        moving = s < schedule.duration
        q, dq, ddq = evaluate(schedule.coeffs[:, :, None], s[moving])
        rows = seg[moving]
        out[rows, 0:2], out[rows, 2:4], out[rows, 4:6] = q.T, dq.T, ddq.T
        rest = seg[~moving]
        out[rest, 0:2] = schedule.target
        out[rest, 2:] = 0.0
    changes.reset()
    return out
