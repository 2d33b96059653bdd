"""
High-gain observer of Section 3.2: eqs. (21)-(24).

``delta pi_1_dot = pi_2``, ``delta pi_2_dot = -gamma_1 pi_2 - pi_1 + z`` estimates
``z_hat = pi_1`` and ``z_dot_hat = pi_2 / delta`` (23) for every follower.

Discretization (``observer.discretization``): ``exact`` is the zero-order-hold
discretization of this linear system (stable for every step, exact for a held
measurement, used with the real, varying time step of a ROS node); ``euler`` is
forward Euler as in the paper's simulation.  Both use the newest measurement.
Initialization (``observer.initialization``): ``zero`` (``pi(0) = 0``, as printed,
which makes the estimate peak) or ``first_measurement`` (``pi_1 = z(0)``,
``pi_2 = 0``).  ``observer.velocity_limit`` > 0 saturates each component of
``pi_2 / delta`` (the usual protection of output feedback against peaking).
"""

import numpy as np

DISCRETIZATIONS = ('exact', 'euler')
INITIALIZATIONS = ('zero', 'first_measurement')


def zoh_matrices(delta, gamma_1, dt):
    """
    Return ``(Phi, Gamma)`` with ``s_k = Phi s_{k-1} + Gamma z_k`` (per robot).

    ``A = [[0, 1/delta], [-1/delta, -gamma_1/delta]]``, ``B = [0, 1/delta]^T``;
    ``Phi = exp(A dt)`` by the closed form for 2x2 matrices, ``Gamma = A^{-1}(Phi - I)B``.
    ``delta``, ``gamma_1`` are (N,) arrays; returns (N, 2, 2) and (N, 2).
    """
    delta = np.asarray(delta, dtype=float)
    gamma_1 = np.asarray(gamma_1, dtype=float)
    n = delta.shape[0]
    A = np.zeros((n, 2, 2))
    A[:, 0, 1] = 1.0 / delta
    A[:, 1, 0] = -1.0 / delta
    A[:, 1, 1] = -gamma_1 / delta
    half_trace = -0.5 * gamma_1 / delta
    det = 1.0 / delta ** 2
    q = np.sqrt((half_trace ** 2 - det).astype(complex))
    qt = q * dt
    small = np.abs(qt) < 1e-8
    sinhc = np.where(small, dt, np.sinh(qt) / np.where(small, 1.0, q))
    cosh = np.where(small, 1.0, np.cosh(qt))
    scale = np.exp(half_trace * dt)
    c0 = (scale * (cosh - half_trace * sinhc)).real
    c1 = (scale * sinhc).real
    Phi = c0[:, None, None] * np.eye(2) + c1[:, None, None] * A
    # A^{-1} (Phi - I) B, B = (0, 1/delta), A^{-1} = [[-gamma_1 delta, -delta], [delta, 0]]
    M = Phi - np.eye(2)
    MB = M[:, :, 1] / delta[:, None]
    Gamma = np.stack([-gamma_1 * delta * MB[:, 0] - delta * MB[:, 1], delta * MB[:, 0]], axis=-1)
    return Phi, Gamma


class HighGainObserver:
    """Eqs. (21)-(23) for N followers, each output ``z_i`` in R^2."""

    def __init__(self, n_robots, delta, gamma_1, discretization='exact',
                 initialization='first_measurement', velocity_limit=0.0, storage=None):
        if discretization not in DISCRETIZATIONS:
            raise ValueError(f"parameter 'observer.discretization' must be one of "
                             f'{DISCRETIZATIONS}, not {discretization!r}')
        if initialization not in INITIALIZATIONS:
            raise ValueError(f"parameter 'observer.initialization' must be one of "
                             f'{INITIALIZATIONS}, not {initialization!r}')
        self.delta = np.broadcast_to(np.asarray(delta, dtype=float), (n_robots,)).copy()
        self.gamma_1 = np.broadcast_to(np.asarray(gamma_1, dtype=float), (n_robots,)).copy()
        self.discretization = discretization
        self.initialization = initialization
        self.velocity_limit = float(velocity_limit)
        # ``storage = (pi1, pi2, initialized)``: arrays (views) the state lives in,
        # shared with the compiled kernel; always written in place
        if storage is None:
            storage = (np.zeros((n_robots, 2)), np.zeros((n_robots, 2)),
                       np.zeros(n_robots, dtype=bool))
        self.pi1, self.pi2, self.initialized = storage
        self._cache_dt = None

    def reset(self, z=None, mask=None):
        """Re-initialize robots in ``mask`` (all by default) on measurement ``z``."""
        mask = np.ones(self.pi1.shape[0], dtype=bool) if mask is None else mask
        self.pi2[mask] = 0.0
        if z is not None and self.initialization == 'first_measurement':
            self.pi1[mask] = z[mask]
        else:
            self.pi1[mask] = 0.0
        self.initialized[mask] = True

    def reinitialize(self, z, mask=None):
        """
        Restart robots in ``mask`` (all by default) on the measurement ``z``.

        ``pi_1 = z``, ``pi_2 = 0`` whatever ``initialization`` says: after a gap in
        the data the estimate restarts at rest on the measurement instead of peaking.

        Parameters
        ----------
        z : ndarray, shape (N, 2)
            Measured formation outputs (9), m.
        mask : ndarray of bool, shape (N,), optional
            Robots to restart.

        """
        mask = np.ones(self.pi1.shape[0], dtype=bool) if mask is None else mask
        self.pi1[mask] = z[mask]
        self.pi2[mask] = 0.0
        self.initialized[mask] = True

    def _matrices(self, dt):
        """``(Phi, Gamma)`` of :func:`zoh_matrices` for ``dt`` (cached for the last ``dt``)."""
        if self._cache_dt != dt:
            self._cache = zoh_matrices(self.delta, self.gamma_1, dt)
            self._cache_dt = dt
            Phi, Gamma = self._cache
            # (N, 1) columns that broadcast against (N, 2) states without indexing per step
            self._columns = tuple(np.ascontiguousarray(c[:, None]) for c in (
                Phi[:, 0, 0], Phi[:, 0, 1], Gamma[:, 0], Phi[:, 1, 0], Phi[:, 1, 1], Gamma[:, 1]))
        return self._cache

    def update(self, z, dt):
        """
        Advance by ``dt`` (s; scalar or per robot (N,)) with measurement ``z`` (N, 2).

        Returns ``z_dot_hat``.  A robot seen for the first time is initialized
        instead of advanced; a robot with ``dt <= 0`` keeps its state.
        """
        any_fresh = not self.initialized.all()
        if any_fresh:
            fresh = ~self.initialized
            self.reset(z, fresh)
        dt = np.asarray(dt, dtype=float)
        uniform = dt.ndim == 0 or bool(np.all(dt == dt.flat[0]))
        step = float(dt.flat[0]) if uniform else None
        if step is not None and step <= 0.0:
            return self.rate()
        if self.discretization == 'euler':
            k = ((np.maximum(dt, 0.0) if step is None else step) / self.delta)[:, None]
            pi1 = self.pi1 + k * self.pi2
            pi2 = self.pi2 + k * (-self.gamma_1[:, None] * self.pi2 - self.pi1 + z)
        else:
            if step is not None:
                self._matrices(step)
                p00, p01, g0, p10, p11, g1 = self._columns
            else:
                Phi, Gamma = zoh_matrices(self.delta, self.gamma_1, np.maximum(dt, 0.0))
                p00, p01, g0 = Phi[:, 0, 0, None], Phi[:, 0, 1, None], Gamma[:, 0, None]
                p10, p11, g1 = Phi[:, 1, 0, None], Phi[:, 1, 1, None], Gamma[:, 1, None]
            pi1 = p00 * self.pi1 + p01 * self.pi2 + g0 * z
            pi2 = p10 * self.pi1 + p11 * self.pi2 + g1 * z
        if step is None:  # robots without a positive step keep their state
            hold = dt <= 0.0
            pi1[hold] = self.pi1[hold]
            pi2[hold] = self.pi2[hold]
        if any_fresh:  # freshly initialized robots keep their initial state
            pi1[fresh] = self.pi1[fresh]
            pi2[fresh] = self.pi2[fresh]
        self.pi1[...] = pi1
        self.pi2[...] = pi2
        return self.rate()

    def rate(self):
        """``z_dot_hat = pi_2 / delta`` (23), saturated if ``velocity_limit`` > 0."""
        rate = self.pi2 / self.delta[:, None]
        lim = self.velocity_limit
        if lim > 0.0:  # np.clip without its Python wrapper
            rate = np.minimum(np.maximum(rate, -lim), lim)
        return rate
