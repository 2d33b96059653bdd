"""
Formation controllers: the proposed law (13), (29)-(33) and the comparison (60)-(61).

Both run the high-gain observer (21)-(24) on the formation output (9), an RBF
network (16)-(17) with adaptive law (31) and a robust term ``H alpha_M_hat`` with
adaptive law (32).  Adaptive laws are integrated with forward Euler over the real
time step.  Every array is ``(N, ...)``; one instance controls N followers.
"""

from dataclasses import dataclass

import numpy as np

from .formation import drift, formation_rate_matrix, validate_formation
from .geometry import unwrap_towards
from .model import RobotParameters
from .observer import HighGainObserver
from .rbf import RBFBasis

CONTROLLERS = ('proposed', 'comparison')
INPUT_MAPS = ('wheel', 'generalized')


def _vec2(params, key):
    value = np.asarray(params[key], dtype=float).reshape(-1)
    if value.size == 1:
        value = np.repeat(value, 2)
    if value.size != 2:
        raise ValueError(f'parameter {key!r} must have 2 elements, got {value.size}')
    if not np.all(np.isfinite(value)):
        raise ValueError(f'parameter {key!r} must be finite')
    return value


def _positive(params, key, allow_zero=False):
    try:
        value = np.asarray(params[key], dtype=float)
    except KeyError:
        raise KeyError(f'missing parameter {key!r}') from None
    ok = value >= 0.0 if allow_zero else value > 0.0
    if not np.all(np.isfinite(value)) or not np.all(ok):
        rule = 'non-negative' if allow_zero else 'positive'
        raise ValueError(f'parameter {key!r} must be finite and {rule}, got {value.tolist()}')
    return value


@dataclass(frozen=True)
class AdaptiveGains:
    """Gains of the observer and the adaptive laws (31)-(32), shared by both laws."""

    delta: float
    gamma_1: float
    gamma_w: np.ndarray
    sigma_w: np.ndarray
    gamma_alpha: float
    omega: np.ndarray
    eps_alpha: np.ndarray
    alpha_m0: np.ndarray
    alpha_m_initial: np.ndarray

    @classmethod
    def parse(cls, params, prefix):
        """Read ``<prefix>.delta`` ... from dotted parameters, validating each."""
        return {
            'delta': float(_positive(params, prefix + 'delta')),
            'gamma_1': float(_positive(params, prefix + 'gamma_1')),
            'gamma_w': _positive(params, prefix + 'gamma_w') * np.ones(2),
            'sigma_w': _positive(params, prefix + 'sigma_w', allow_zero=True) * np.ones(2),
            'gamma_alpha': float(_positive(params, prefix + 'gamma_alpha', allow_zero=True)),
            'omega': _positive(params, prefix + 'omega', allow_zero=True) * np.ones(2),
            'eps_alpha': _positive(params, prefix + 'eps_alpha') * np.ones(2),
            'alpha_m0': _vec2(params, prefix + 'alpha_m0'),
            'alpha_m_initial': _vec2(params, prefix + 'alpha_m_initial')}


@dataclass(frozen=True)
class ProposedGains(AdaptiveGains):
    """Gains of the proposed controller (29)-(33) (``proposed.*``)."""

    k_p: np.ndarray
    lambda_p: np.ndarray

    @classmethod
    def from_params(cls, params, prefix='proposed.'):
        """Build from dotted parameters."""
        return cls(k_p=_positive(params, prefix + 'k_p') * np.ones(2),
                   lambda_p=_positive(params, prefix + 'lambda_p') * np.ones(2),
                   **AdaptiveGains.parse(params, prefix))

    def condition_55(self):
        """Return the violated parts of condition (55) as messages (empty if it holds)."""
        problems = []
        if not np.min(self.k_p - 1.0) > np.max(self.lambda_p):
            problems.append('lambda_min(k_p - I) > lambda_max(Lambda_p) fails: '
                            f'{np.min(self.k_p - 1.0):g} <= {np.max(self.lambda_p):g}')
        if not np.min(self.lambda_p ** 2) > 0.5 * np.max(self.lambda_p):
            problems.append('lambda_min(Lambda_p^2) > 0.5 lambda_max(Lambda_p) fails')
        if not np.min(self.omega) > 1.0:
            problems.append(f'lambda_min(Omega) > 1 fails: {np.min(self.omega):g} <= 1')
        return problems


@dataclass(frozen=True)
class ComparisonGains(AdaptiveGains):
    """Gains of the comparison controller (60)-(61) (``comparison.*``)."""

    k_1: float
    k_2: float
    input_map: str
    nn_sign: float

    @classmethod
    def from_params(cls, params, prefix='comparison.'):
        """Build from dotted parameters."""
        input_map = str(params[prefix + 'input_map'])
        if input_map not in INPUT_MAPS:
            raise ValueError(f'parameter {prefix + "input_map"!r} must be one of {INPUT_MAPS}')
        sign = float(params[prefix + 'nn_sign'])
        if sign not in (1.0, -1.0):
            raise ValueError(f'parameter {prefix + "nn_sign"!r} must be +1 or -1')
        return cls(k_1=float(_positive(params, prefix + 'k_1')),
                   k_2=float(_positive(params, prefix + 'k_2')),
                   input_map=input_map, nn_sign=sign, **AdaptiveGains.parse(params, prefix))


@dataclass(frozen=True)
class ObserverOptions:
    """``observer.*`` parameters (see :mod:`.observer`)."""

    discretization: str
    initialization: str
    velocity_limit: float

    @classmethod
    def from_params(cls, params, prefix='observer.'):
        """Build from dotted parameters."""
        return cls(str(params[prefix + 'discretization']),
                   str(params[prefix + 'initialization']),
                   float(_positive(params, prefix + 'velocity_limit', allow_zero=True)))


@dataclass
class ControlOutput:
    """What one control step computed, per follower (for publishing and metrics)."""

    u: np.ndarray              # (N, 2) voltages sent, within the limit
    u_commanded: np.ndarray    # (N, 2) before saturation
    z: np.ndarray              # (N, 2) measured formation output (9)
    e: np.ndarray              # (N, 2) formation error z - z_d (measured)
    z_dot_hat: np.ndarray      # (N, 2) observer estimate (23)
    v_hat: np.ndarray          # (N, 2) velocity estimate (24)
    error_signal: np.ndarray   # (N, 2) e_f_hat (29) or z_2_hat (60)
    w_norm: np.ndarray         # (N, 2) ||w_1_hat||, ||w_2_hat||
    alpha_m: np.ndarray        # (N, 2) alpha_M_hat


def inv2(A):
    """Inverse of a stack of 2x2 matrices (N, 2, 2)."""
    det = A[..., 0, 0] * A[..., 1, 1] - A[..., 0, 1] * A[..., 1, 0]
    inv = np.empty_like(A)
    inv[..., 0, 0] = A[..., 1, 1]
    inv[..., 0, 1] = -A[..., 0, 1]
    inv[..., 1, 0] = -A[..., 1, 0]
    inv[..., 1, 1] = A[..., 0, 0]
    return inv / det[..., None, None]


def matvec(A, x):
    """Batched ``A @ x`` for (N, 2, 2) and (N, 2)."""
    out = np.empty(A.shape[:-1])
    out[..., 0] = A[..., 0, 0] * x[..., 0] + A[..., 0, 1] * x[..., 1]
    out[..., 1] = A[..., 1, 0] * x[..., 0] + A[..., 1, 1] * x[..., 1]
    return out


class FormationController:
    """
    State and shared machinery of both control laws for N followers.

    ``rho``, ``theta`` (N,) are the formation vectors; ``nominal`` the model the
    controller believes (used for the decoupling matrix of the proposed law).
    """

    name = None

    def __init__(self, gains, nominal: RobotParameters, rbf: RBFBasis, observer: ObserverOptions,
                 voltage_limit, rho, theta):
        self.gains = gains
        self.nominal = nominal
        self.rbf = rbf
        self.voltage_limit = float(voltage_limit)
        self.rho = np.array(rho, dtype=float).reshape(-1)
        self.theta = np.array(theta, dtype=float).reshape(-1)
        validate_formation(self.rho, self.theta)
        n = self.rho.shape[0]
        self.n = n
        self.observer = HighGainObserver(n, gains.delta, gains.gamma_1, observer.discretization,
                                         observer.initialization, observer.velocity_limit)
        self.w = np.zeros((n, 2, rbf.size))
        self.alpha = np.tile(gains.alpha_m_initial, (n, 1))
        self.heading = np.zeros(n)
        self._have_heading = np.zeros(n, dtype=bool)
        self.formation_rates = np.zeros((n, 4))  # rho_dot, theta_dot, rho_ddot, theta_ddot
        # constant part of D_hat^{-1} = B_bar^{-1} M_bar J^{-1} / K_1 (12), (13)
        self._input_gain = np.linalg.solve(nominal.B_bar, nominal.M_bar) / nominal.K1
        self._gamma_w = gains.gamma_w[None, :, None]
        self._sigma_w = gains.sigma_w[None, :, None]

    @property
    def formation_moving(self):
        """Return True while any formation vector changes (non-zero q_dot or q_ddot)."""
        return bool(self.formation_rates.any())

    def adopt_state(self, old, keep_observer=True):
        """
        Take over the state of controller ``old`` (after a live parameter change).

        Keeps NN weights, ``alpha_M``, the unwrapped heading and formation rates when
        the law and the RBF size are the same; the observer state too unless
        ``keep_observer`` is False (a new formation vector changes the observed
        output). Returns False, keeping a fresh state, when the laws differ.
        """
        if type(old) is not type(self) or old.w.shape != self.w.shape:
            return False
        self.w[...] = old.w
        self.alpha[...] = old.alpha
        self.heading = old.heading.copy()
        self._have_heading = old._have_heading.copy()
        self.formation_rates = old.formation_rates.copy()
        if keep_observer:
            self.observer.pi1 = old.observer.pi1.copy()
            self.observer.pi2 = old.observer.pi2.copy()
            self.observer.initialized = old.observer.initialized.copy()
        return True

    def set_formation(self, rho, theta, rates=None):
        """
        Set the formation vectors (and their rates) in place, without validation.

        The caller validated them (a runtime change validates its whole path,
        :mod:`wmr_formation_ros.core.formation_schedule`).

        Parameters
        ----------
        rho : float or ndarray, shape (N,)
            Formation distances, m.
        theta : float or ndarray, shape (N,)
            Formation angles, rad.
        rates : ndarray, shape (N, 4) or (4,), optional
            ``(rho_dot, theta_dot, rho_ddot, theta_ddot)`` (m/s, rad/s, m/s^2,
            rad/s^2); unchanged when None.

        """
        self.rho[...] = rho
        self.theta[...] = theta
        if rates is not None:
            self.formation_rates[...] = rates

    def reset(self, mask=None, adaptation=False):
        """Forget the observer (and optionally the adaptive estimates) of ``mask``."""
        mask = np.ones(self.n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        self.observer.initialized[mask] = False
        self._have_heading[mask] = False
        if adaptation:
            self.w[mask] = 0.0
            self.alpha[mask] = self.gains.alpha_m_initial

    def _heading(self, yaw):
        unwrapped = unwrap_towards(self.heading, yaw)
        if not self._have_heading.all():
            fresh = ~self._have_heading
            unwrapped[fresh] = yaw[fresh]
            self._have_heading[:] = True
        self.heading = unwrapped
        return unwrapped

    def _observe(self, pose, dt):
        """
        Observer and velocity estimate (24) with continuous heading.

        Returns the pose with unwrapped heading, ``z`` (9), ``z_dot_hat`` (23),
        ``J^{-1}`` (10), ``v_hat`` (24), :attr:`formation_moving` and the
        trigonometric terms ``(cos phi, sin phi, rho cos psi, rho sin psi)``,
        ``psi = phi + theta``, that the output, the Jacobian and the drift share
        (computed once per step, with the operations of :func:`.output`,
        :func:`.jacobian` and :func:`inv2`, so the results are bit-identical).
        """
        n = self.n
        p = np.array(pose, dtype=float).reshape(n, 3)
        phi = self._heading(p[:, 2])
        p[:, 2] = phi
        rho = self.rho
        psi = phi + self.theta
        c_phi, s_phi = np.cos(phi), np.sin(phi)
        rc, rs = rho * np.cos(psi), rho * np.sin(psi)
        z = np.empty((n, 2))                                     # (9)
        z[:, 0] = p[:, 0] + rc
        z[:, 1] = p[:, 1] + rs
        z_dot_hat = self.observer.update(z, dt)
        # J = [[cos phi, -rho sin psi], [sin phi, rho cos psi]] (10); det J = rho cos theta
        Jinv = np.empty((n, 2, 2))
        Jinv[:, 0, 0] = rc
        Jinv[:, 0, 1] = rs
        Jinv[:, 1, 0] = -s_phi
        Jinv[:, 1, 1] = c_phi
        Jinv /= (c_phi * rc + rs * s_phi)[:, None, None]
        rate = z_dot_hat
        moving = self.formation_moving
        if moving:
            R = formation_rate_matrix(p, rho, self.theta)
            rate = z_dot_hat - matvec(R, self.formation_rates[:, :2])
        v_hat = matvec(Jinv, rate)
        return p, z, z_dot_hat, Jinv, v_hat, moving, (c_phi, s_phi, rc, rs)

    def _features(self, p, v_hat):
        """RBF features (17) at ``x_hat = (p, v_hat)`` and the network output (16)."""
        x = np.empty((self.n, 5))
        x[:, :3] = p
        x[:, 3:] = v_hat
        xi = self.rbf(x)
        return xi, np.einsum('nkl,nl->nk', self.w, xi)

    def _adapt(self, xi, signal, H, dt):
        """Euler step of (31) and (32) driven by ``signal`` (e_f_hat or z_2_hat)."""
        g = self.gains
        if dt <= 0.0:
            return
        self.w += dt * self._gamma_w * (xi[:, None, :] * signal[:, :, None]
                                        - self._sigma_w * self.w)
        self.alpha += dt * g.gamma_alpha * (H * signal - g.omega * (self.alpha - g.alpha_m0))

    def _finish(self, u_cmd, p, z, e, z_dot_hat, v_hat, signal):
        lim = self.voltage_limit
        u = np.minimum(np.maximum(u_cmd, -lim), lim)  # np.clip without its Python wrapper
        finite = np.isfinite(u_cmd)
        if not finite.all():  # a non-finite command (NaN or inf) never reaches a motor
            u[~finite.all(axis=1)] = 0.0
        w = self.w
        return ControlOutput(u=u, u_commanded=u_cmd, z=z, e=e, z_dot_hat=z_dot_hat, v_hat=v_hat,
                             error_signal=signal, w_norm=np.sqrt(np.add.reduce(w * w, axis=2)),
                             alpha_m=self.alpha.copy())

    def step(self, pose, z_d, z_d_dot, z_d_ddot, dt):
        """
        Compute voltages from measured poses (N, 3) and the leader reference.

        A robot whose pose (or the reference) is not finite keeps its observer,
        heading and adaptive state untouched and gets zero voltage: one corrupted
        measurement never poisons the state nor reaches a motor.
        """
        pose = np.asarray(pose, dtype=float).reshape(self.n, 3)
        valid = np.isfinite(pose).all(axis=1)
        if not (np.isfinite(z_d).all() and np.isfinite(z_d_dot).all()
                and np.isfinite(z_d_ddot).all()):
            valid[:] = False
        if valid.all():
            return self._law(pose, z_d, z_d_dot, z_d_ddot, dt)
        bad = ~valid
        saved = [(obj, name, getattr(obj, name)[bad].copy()) for obj, name in self._state_slots()]
        out = self._law(np.where(valid[:, None], pose, 0.0), np.nan_to_num(z_d),
                        np.nan_to_num(z_d_dot), np.nan_to_num(z_d_ddot), dt)
        for obj, name, rows in saved:
            getattr(obj, name)[bad] = rows
        out.u[bad] = 0.0
        out.alpha_m[bad] = self.alpha[bad]
        out.w_norm[bad] = np.linalg.norm(self.w[bad], axis=2)
        return out

    def _state_slots(self):
        """(object, attribute) of per-robot state, restored for robots with invalid input."""
        obs = self.observer
        return ((obs, 'pi1'), (obs, 'pi2'), (obs, 'initialized'), (self, 'heading'),
                (self, '_have_heading'), (self, 'w'), (self, 'alpha'))

    def _law(self, pose, z_d, z_d_dot, z_d_ddot, dt):
        raise NotImplementedError


class ProposedController(FormationController):
    """Eq. (33): feedback linearization (13) with the PD-like outer law (30)."""

    name = 'proposed'

    def _law(self, pose, z_d, z_d_dot, z_d_ddot, dt):
        """One control period; ``z_d*`` are (2,) or (N, 2) leader position derivatives."""
        g = self.gains
        p, z, z_dot_hat, Jinv, v_hat, moving, trig = self._observe(pose, dt)
        e = z - z_d
        e_dot_hat = z_dot_hat - z_d_dot                          # (33)
        tanh_e = np.tanh(e)
        ef_hat = e_dot_hat + g.lambda_p * tanh_e                 # (29)
        xi, nn = self._features(p, v_hat)                        # (17) at x_hat, (16)
        H = np.tanh(ef_hat / g.eps_alpha)
        sech2 = 1.0 - tanh_e ** 2
        eta = (z_d_ddot - g.k_p * ef_hat - g.lambda_p * sech2 * e_dot_hat - nn
               - H * self.alpha)                                 # (30)
        if moving:
            q = self.formation_rates
            a = drift(p, v_hat, self.rho, self.theta, q[:, 0], q[:, 1], q[:, 2], q[:, 3])
        else:  # L_f^2 h of (12) as drift() computes it, from the shared trigonometric terms
            c_phi, s_phi, rc, rs = trig
            v1, v2 = v_hat[:, 0], v_hat[:, 1]
            a = np.empty((self.n, 2))
            a[:, 0] = v2 * (-s_phi * v1 - rc * v2)
            a[:, 1] = v2 * (c_phi * v1 - rs * v2)
        u_cmd = matvec(self._input_gain @ Jinv, eta - a)         # (13), D_hat^{-1}(eta - L_f^2 h)
        self._adapt(xi, ef_hat, H, dt)                            # (31), (32)
        return self._finish(u_cmd, p, z, e, z_dot_hat, v_hat, ef_hat)


class ComparisonController(FormationController):
    """Eqs. (60)-(61): the backstepping-like law of ref. [26] with (31)-(32)."""

    name = 'comparison'

    def _law(self, pose, z_d, z_d_dot, z_d_ddot, dt):
        """One control period (the law uses no leader velocity feedforward)."""
        g = self.gains
        p, z, z_dot_hat, Jinv, v_hat, _, _ = self._observe(pose, dt)
        z1 = z - z_d
        Jz1 = matvec(Jinv, z1)
        alpha_1 = -g.k_1 * Jz1                                   # (61)
        z2_hat = v_hat - alpha_1
        xi, nn = self._features(p, v_hat)
        H = np.tanh(z2_hat / g.eps_alpha)
        nu = -Jz1 - g.k_2 * z2_hat + g.nn_sign * nn - H * self.alpha  # (60)
        if g.input_map == 'generalized':
            b = self.nominal.b
            u_cmd = np.stack([nu[:, 0] + nu[:, 1] / b, nu[:, 0] - nu[:, 1] / b], axis=-1)
        else:
            u_cmd = nu
        self._adapt(xi, z2_hat, H, dt)
        return self._finish(u_cmd, p, z, z1, z_dot_hat, v_hat, z2_hat)


def build_controller(params, rho, theta, kind=None):
    """
    Build the configured controller for N followers from dotted parameters.

    Parameters
    ----------
    params : mapping
        One node's parameter view, dotted names (``controller``, ``voltage_limit`` V,
        ``robot.*`` SI units, ``rbf.centers``/``rbf.widths``, ``observer.*`` and the
        gains ``proposed.*`` or ``comparison.*``); each value is validated and a
        ``ValueError``/``KeyError`` names the parameter.
    rho : array_like, shape (N,)
        Formation distances, m (> 0).
    theta : array_like, shape (N,)
        Formation angles, rad (``|theta| < pi/2``, condition checked by
        :func:`.formation.validate_formation`).
    kind : str, optional
        ``proposed`` (33) or ``comparison`` (60)-(61); default ``params['controller']``.

    Returns
    -------
    FormationController
        :class:`ProposedController` or :class:`ComparisonController`; its
        :meth:`~FormationController.step` takes poses (N, 3) and returns voltages (N, 2).

    """
    kind = str(params['controller']) if kind is None else kind
    if kind not in CONTROLLERS:
        raise ValueError(f"parameter 'controller' must be one of {CONTROLLERS}, not {kind!r}")
    gains = (ProposedGains if kind == 'proposed' else ComparisonGains).from_params(params)
    cls = ProposedController if kind == 'proposed' else ComparisonController
    limit = float(_positive(params, 'voltage_limit'))
    rbf = RBFBasis(params['rbf.centers'], params['rbf.widths'])
    return cls(gains, RobotParameters.from_params(params), rbf,
               ObserverOptions.from_params(params), limit, rho, theta)
