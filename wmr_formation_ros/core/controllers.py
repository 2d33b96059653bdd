"""
Formation controllers: the proposed law (13), (29)-(33) and the comparison (60)-(61).

Both run the high-gain observer (21)-(24) on the formation output (9), an RBF
network (16)-(17) with adaptive law (31) and a robust term ``H alpha_M_hat`` with
adaptive law (32).  Adaptive laws are integrated with forward Euler over the real
time step.  Every array is ``(N, ...)``; one instance controls N followers, each
with its own row of gains (:attr:`FormationController.table`), so a batch of
candidate gain sets is one controller.

Two implementations compute the same step: the compiled kernel
(:func:`.kernel.control_step`, used when numba is available) and the readable,
vectorized numpy form of this module (:meth:`FormationController.step_numpy`),
which is the reference in the tests and the fallback on a computer without numba.
"""

from dataclasses import dataclass

import numpy as np

from . import kernel as K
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
    v_dot: np.ndarray = None   # (N, 2) the law's intended v_dot (the safety filter's start)


def matvec(A, x):
    """Batched ``A @ x`` for (N, 2, 2) and (N, 2)."""
    out = np.empty(A.shape[:-1])
    out[..., 0] = A[..., 0, 0] * x[..., 0] + A[..., 0, 1] * x[..., 1]
    out[..., 1] = A[..., 1, 0] * x[..., 0] + A[..., 1, 1] * x[..., 1]
    return out


def gain_table(gains, kind, nominal, voltage_limit, observer, n=1):
    """
    One row of :mod:`.kernel`'s gain table per robot, from one gain set.

    Parameters
    ----------
    gains : ProposedGains or ComparisonGains
        The validated gain set.
    kind : {'proposed', 'comparison'}
        Control law.
    nominal : RobotParameters
        Model of the decoupling matrix ``D_hat`` (13) and of ``b`` in (60).
    voltage_limit : float
        V, per-wheel saturation.
    observer : ObserverOptions
        Observer discretization, initialization and velocity limit.
    n : int
        Number of identical rows.

    Returns
    -------
    numpy.ndarray, (n, kernel.N_GAINS)

    """
    row = np.zeros(K.N_GAINS)
    g = gains
    row[K.G_LAW] = K.LAW_PROPOSED if kind == 'proposed' else K.LAW_COMPARISON
    row[K.G_DELTA], row[K.G_GAMMA1] = g.delta, g.gamma_1
    if kind == 'proposed':
        row[[K.G_KP1, K.G_KP2]] = g.k_p
        row[[K.G_LP1, K.G_LP2]] = g.lambda_p
    else:
        row[K.G_K1], row[K.G_K2] = g.k_1, g.k_2
        row[K.G_NN_SIGN] = g.nn_sign
        row[K.G_GENERALIZED] = 1.0 if g.input_map == 'generalized' else 0.0
    row[[K.G_GW1, K.G_GW2]] = g.gamma_w
    row[[K.G_SW1, K.G_SW2]] = g.sigma_w
    row[K.G_GA] = g.gamma_alpha
    row[[K.G_OM1, K.G_OM2]] = g.omega
    row[[K.G_EPS1, K.G_EPS2]] = g.eps_alpha
    row[[K.G_AM01, K.G_AM02]] = g.alpha_m0
    row[K.G_VLIM] = voltage_limit
    row[K.G_OBS_VLIM] = observer.velocity_limit
    row[K.G_OBS_EULER] = 1.0 if observer.discretization == 'euler' else 0.0
    row[K.G_OBS_ZERO_INIT] = 1.0 if observer.initialization == 'zero' else 0.0
    row[K.G_B] = nominal.b
    # constant part of D_hat^{-1} = B_bar^{-1} M_bar J^{-1} / K_1 (12), (13)
    row[[K.G_IG00, K.G_IG01, K.G_IG10, K.G_IG11]] = (
        np.linalg.solve(nominal.B_bar, nominal.M_bar) / nominal.K1).reshape(-1)
    return np.tile(row, (n, 1))


class FormationController:
    """
    State and step of N followers, each with its own gains.

    Parameters
    ----------
    gains : ProposedGains or ComparisonGains
        The gain set (of every robot unless ``table`` is given).
    nominal : RobotParameters
        The model the controller believes (decoupling matrix of the proposed law).
    rbf : RBFBasis
        Network basis, shared by all robots (widths may differ per robot through
        ``inv_width_sq``).
    observer : ObserverOptions
    voltage_limit : float
        V.
    rho, theta : array_like, (N,)
        Formation vectors (m, rad).
    table : numpy.ndarray, (N, kernel.N_GAINS), optional
        Per-robot gains (a batch of candidates); overrides ``gains`` row by row.
    inv_width_sq : numpy.ndarray, (N, l, D), optional
        Per-robot RBF widths as ``1 / c^2``.
    compiled : bool, optional
        Use the compiled kernel (default: when numba is available).

    """

    name = None

    def __init__(self, gains, nominal: RobotParameters, rbf: RBFBasis, observer: ObserverOptions,
                 voltage_limit, rho, theta, table=None, inv_width_sq=None, compiled=None):
        self.gains = gains
        self.nominal = nominal
        self.rbf = rbf
        self.voltage_limit = float(voltage_limit)
        rho = np.array(rho, dtype=float).reshape(-1)
        theta = np.array(theta, dtype=float).reshape(-1)
        validate_formation(rho, theta)
        n = rho.shape[0]
        self.n = n
        # packed per-robot arrays shared with the compiled kernel (kernel.N_FORM, N_STATE);
        # the attributes below are views into them and are only ever written in place
        self.form = np.zeros((n, K.N_FORM))
        self.state = np.zeros((n, K.N_STATE))
        self.flags = np.zeros((n, 2), dtype=np.bool_)
        self.form[:, 0], self.form[:, 1] = rho, theta
        self.rho, self.theta = self.form[:, 0], self.form[:, 1]
        self.formation_rates = self.form[:, 2:6]   # rho_dot, theta_dot, rho_ddot, theta_ddot
        self.heading = self.state[:, K.S_HEADING]
        self.alpha = self.state[:, K.S_ALPHA:K.S_ALPHA + 2]
        self._have_heading = self.flags[:, 1]
        self.table = (gain_table(gains, self.name, nominal, voltage_limit, observer, n)
                      if table is None else np.ascontiguousarray(table, dtype=float))
        if self.table.shape != (n, K.N_GAINS):
            raise ValueError(f'gain table must be ({n}, {K.N_GAINS}), got {self.table.shape}')
        self.inv_width_sq = np.ascontiguousarray(
            np.broadcast_to(rbf.inv_width_sq, (n,) + rbf.inv_width_sq.shape)
            if inv_width_sq is None else inv_width_sq, dtype=float)
        self.observer = HighGainObserver(
            n, self.table[:, K.G_DELTA], self.table[:, K.G_GAMMA1], observer.discretization,
            observer.initialization, observer.velocity_limit,
            storage=(self.state[:, K.S_PI1:K.S_PI1 + 2], self.state[:, K.S_PI2:K.S_PI2 + 2],
                     self.flags[:, 0]))
        self.w = np.zeros((n, 2, rbf.size))
        self.alpha[...] = gains.alpha_m_initial
        self.compiled = K.COMPILED if compiled is None else bool(compiled and K.COMPILED)
        self.inputs = self._inp = np.zeros((n, K.N_IN))
        self.outputs = np.zeros((n, K.N_OUT))
        self._valid = np.empty(n, dtype=np.bool_)
        self._kernel_args = (self._inp, self.table, self.form, self.rbf.centers,
                             self.inv_width_sq, self.rbf.code, self.state, self.flags, self.w,
                             self.outputs, self._valid)

    @property
    def formation_moving(self):
        """Return True while any formation vector changes (non-zero q_dot or q_ddot)."""
        return bool(self.formation_rates.any())

    def adopt_state(self, old, keep_observer=True):
        """
        Take over the state of controller ``old`` (after a live parameter change).

        Keeps NN weights, ``alpha_M``, the unwrapped heading and formation rates when
        the law and the RBF basis are the same; the observer state too unless
        ``keep_observer`` is False (a new formation vector changes the observed
        output). Returns False, keeping a fresh state, when the laws differ.
        """
        if type(old) is not type(self) or old.w.shape != self.w.shape \
                or old.rbf.mode != self.rbf.mode:
            return False
        self.w[...] = old.w
        self.alpha[...] = old.alpha
        self.heading[...] = old.heading
        self._have_heading[...] = old._have_heading
        self.formation_rates[...] = old.formation_rates
        if keep_observer:
            self.observer.pi1[...] = old.observer.pi1
            self.observer.pi2[...] = old.observer.pi2
            self.observer.initialized[...] = old.observer.initialized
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

    def _input(self, pose, z_d, z_d_dot, z_d_ddot, dt):
        """Pack one step's inputs into the kernel's (N, ``N_IN``) row layout."""
        inp = self._inp
        inp[:, 0:3] = pose
        inp[:, 3:5] = z_d
        inp[:, 5:7] = z_d_dot
        inp[:, 7:9] = z_d_ddot
        inp[:, 9] = dt
        return inp

    def compute(self):
        """
        Run the compiled step on caller-packed inputs: the lean path of :meth:`step`.

        The caller writes row ``i`` of :attr:`inputs` (N, ``kernel.N_IN``) =
        ``(x, y, phi, z_d (2), z_d_dot (2), z_d_ddot (2), dt)`` as :meth:`step` takes
        them, and reads :attr:`outputs` (N, ``kernel.N_OUT``; columns ``kernel.O_*``),
        which the next call overwrites.  Needs the compiled kernel (``compiled``).
        """
        K.control_step(*self._kernel_args)
        return self.outputs

    def step(self, pose, z_d, z_d_dot, z_d_ddot, dt):
        """
        Compute voltages from measured poses and the leader reference.

        Parameters
        ----------
        pose : array_like, (N, 3)
            Measured ``(x, y, phi)`` (m, m, rad; the yaw may be wrapped).
        z_d, z_d_dot, z_d_ddot : array_like, (2,) or (N, 2)
            Leader position (m) and its first two derivatives (m/s, m/s^2).
        dt : float or array_like (N,)
            s since the previous step (0 on the first).

        Returns
        -------
        ControlOutput
            A robot whose pose (or reference) is not finite keeps its observer,
            heading and adaptive state untouched and gets zero voltage (its other
            outputs are NaN): one corrupted measurement never poisons the state nor
            reaches a motor.

        """
        if not self.compiled:
            return self.step_numpy(pose, z_d, z_d_dot, z_d_ddot, dt)
        self._input(np.reshape(pose, (self.n, 3)), z_d, z_d_dot, z_d_ddot, dt)
        out = self.compute().copy()
        return ControlOutput(u=out[:, 0:2], u_commanded=out[:, 2:4], z=out[:, 4:6],
                             e=out[:, 6:8], z_dot_hat=out[:, 8:10], v_hat=out[:, 10:12],
                             error_signal=out[:, 12:14], w_norm=out[:, 14:16],
                             alpha_m=self.alpha.copy(), v_dot=out[:, 16:18])

    # ---- the readable numpy reference --------------------------------------------------------

    def step_numpy(self, pose, z_d, z_d_dot, z_d_ddot, dt):
        """:meth:`step` in vectorized numpy (the reference; the fallback without numba)."""
        n = self.n
        pose = np.array(pose, dtype=float).reshape(n, 3)
        ref = self._input(pose, z_d, z_d_dot, z_d_ddot, dt)[:, 3:9].copy()
        dt = np.broadcast_to(np.asarray(dt, dtype=float), (n,)).copy()
        valid = np.isfinite(pose).all(axis=1) & np.isfinite(ref).all(axis=1)
        if valid.all():
            return self._law(pose, ref, dt)
        bad = ~valid
        saved = [(obj, name, getattr(obj, name)[bad].copy()) for obj, name in self._state_slots()]
        out = self._law(np.where(valid[:, None], pose, 0.0), np.where(valid[:, None], ref, 0.0),
                        dt)
        for obj, name, rows in saved:
            getattr(obj, name)[bad] = rows
        out.u[bad] = 0.0
        for arr in (out.u_commanded, out.z, out.e, out.z_dot_hat, out.v_hat, out.error_signal,
                    out.v_dot):
            arr[bad] = np.nan
        out.alpha_m[bad] = self.alpha[bad]
        out.w_norm[bad] = np.linalg.norm(self.w[bad], axis=2)
        return out

    def _state_slots(self):
        """(object, attribute) of per-robot state, restored for robots with invalid input."""
        obs = self.observer
        return ((obs, 'pi1'), (obs, 'pi2'), (obs, 'initialized'), (self, 'heading'),
                (self, '_have_heading'), (self, 'w'), (self, 'alpha'))

    def _heading(self, yaw):
        unwrapped = unwrap_towards(self.heading, yaw)
        fresh = ~self._have_heading
        unwrapped[fresh] = yaw[fresh]
        self._have_heading[:] = True
        self.heading[...] = unwrapped
        return unwrapped

    def _observe(self, pose, dt):
        """
        Observer and velocity estimate (24) with continuous heading.

        Returns the pose with unwrapped heading, ``z`` (9), ``z_dot_hat`` (23),
        ``J^{-1}`` (10), ``v_hat`` (24) and ``cos phi``, ``sin phi``.
        """
        p = pose.copy()
        p[:, 2] = self._heading(p[:, 2])
        phi = p[:, 2]
        z = np.empty((self.n, 2))                                 # (9)
        psi = phi + self.theta
        z[:, 0] = p[:, 0] + self.rho * np.cos(psi)
        z[:, 1] = p[:, 1] + self.rho * np.sin(psi)
        z_dot_hat = self.observer.update(z, dt)
        c_phi, s_phi = np.cos(phi), np.sin(phi)
        rc, rs = self.rho * np.cos(psi), self.rho * np.sin(psi)
        # J = [[cos phi, -rho sin psi], [sin phi, rho cos psi]] (10); det J = rho cos theta
        Jinv = np.empty((self.n, 2, 2))
        Jinv[:, 0, 0] = rc
        Jinv[:, 0, 1] = rs
        Jinv[:, 1, 0] = -s_phi
        Jinv[:, 1, 1] = c_phi
        Jinv /= (c_phi * rc + rs * s_phi)[:, None, None]
        rate = z_dot_hat - matvec(formation_rate_matrix(p, self.rho, self.theta),
                                  self.formation_rates[:, :2])
        return p, z, z_dot_hat, Jinv, matvec(Jinv, rate), c_phi, s_phi

    def _network(self, p, v_hat, c_phi, s_phi):
        """RBF features (17) and the network output (16), in the frame of the law's error."""
        xi = self.rbf(self.rbf.inputs(p, v_hat), self.inv_width_sq)
        return xi, np.einsum('nkl,nl->nk', self.w, xi)

    def _adapt(self, xi, signal, H, dt):
        """Euler step of (31) and (32) driven by ``signal`` (e_f_hat or z_2_hat)."""
        t = self.table
        live = dt > 0.0
        step = np.where(live, dt, 0.0)
        gw = (step[:, None] * t[:, [K.G_GW1, K.G_GW2]])[:, :, None]
        sw = t[:, [K.G_SW1, K.G_SW2]][:, :, None]
        nn_signal = self._network_signal(signal)
        self.w += gw * (xi[:, None, :] * nn_signal[:, :, None] - sw * self.w)
        self.alpha += (step * t[:, K.G_GA])[:, None] * (
            H * signal - t[:, [K.G_OM1, K.G_OM2]] * (self.alpha - t[:, [K.G_AM01, K.G_AM02]]))

    def _network_signal(self, signal):
        return signal

    def _finish(self, u_cmd, z, e, z_dot_hat, v_hat, signal, v_dot):
        lim = self.table[:, K.G_VLIM][:, None]
        u = np.minimum(np.maximum(u_cmd, -lim), lim)
        finite = np.isfinite(u_cmd).all(axis=1)
        u[~finite] = 0.0   # a non-finite command (NaN or inf) never reaches a motor
        w = self.w
        return ControlOutput(u=u, u_commanded=u_cmd, z=z, e=e, z_dot_hat=z_dot_hat, v_hat=v_hat,
                             error_signal=signal, w_norm=np.sqrt(np.sum(w * w, axis=2)),
                             alpha_m=self.alpha.copy(), v_dot=v_dot)

    def _law(self, pose, ref, dt):
        raise NotImplementedError


class ProposedController(FormationController):
    """Eq. (33): feedback linearization (13) with the PD-like outer law (30)."""

    name = 'proposed'

    def _law(self, pose, ref, dt):
        """One control period of the numpy reference."""
        t = self.table
        k_p, lam = t[:, [K.G_KP1, K.G_KP2]], t[:, [K.G_LP1, K.G_LP2]]
        eps = t[:, [K.G_EPS1, K.G_EPS2]]
        p, z, z_dot_hat, Jinv, v_hat, c_phi, s_phi = self._observe(pose, dt)
        self._rot = (c_phi, s_phi)
        e = z - ref[:, 0:2]
        e_dot_hat = z_dot_hat - ref[:, 2:4]                      # (33)
        tanh_e = np.tanh(e)
        ef_hat = e_dot_hat + lam * tanh_e                        # (29)
        xi, nn = self._network(p, v_hat, c_phi, s_phi)           # (17) at x_hat, (16)
        if self.rbf.code == K.INPUT_BODY:   # body-frame output rotated into the world frame
            nn = np.stack([c_phi * nn[:, 0] - s_phi * nn[:, 1],
                           s_phi * nn[:, 0] + c_phi * nn[:, 1]], axis=1)
        H = np.tanh(ef_hat / eps)
        eta = (ref[:, 4:6] - k_p * ef_hat - lam * (1.0 - tanh_e ** 2) * e_dot_hat - nn
               - H * self.alpha)                                 # (30)
        q = self.formation_rates
        a = drift(p, v_hat, self.rho, self.theta, q[:, 0], q[:, 1], q[:, 2], q[:, 3])
        ig = t[:, K.G_IG00:K.G_IG11 + 1].reshape(-1, 2, 2)
        u_cmd = matvec(ig @ Jinv, eta - a)                       # (13), D_hat^{-1}(eta - L_f^2 h)
        self._adapt(xi, ef_hat, H, dt)                           # (31), (32)
        return self._finish(u_cmd, z, e, z_dot_hat, v_hat, ef_hat, matvec(Jinv, eta - a))

    def _network_signal(self, signal):
        if self.rbf.code != K.INPUT_BODY:
            return signal
        c, s = self._rot   # the world-frame error seen in the body frame: Rot(phi)^T e_f
        return np.stack([c * signal[:, 0] + s * signal[:, 1],
                         -s * signal[:, 0] + c * signal[:, 1]], axis=1)


class ComparisonController(FormationController):
    """Eqs. (60)-(61): the backstepping-like law of ref. [26] with (31)-(32)."""

    name = 'comparison'

    def _law(self, pose, ref, dt):
        """One control period (the law uses no leader velocity feedforward)."""
        t = self.table
        p, z, z_dot_hat, Jinv, v_hat, c_phi, s_phi = self._observe(pose, dt)
        z1 = z - ref[:, 0:2]
        Jz1 = matvec(Jinv, z1)
        z2_hat = v_hat + t[:, [K.G_K1]] * Jz1                    # z_2 = v - alpha_1, (61)
        xi, nn = self._network(p, v_hat, c_phi, s_phi)           # pseudo-velocity coordinates
        H = np.tanh(z2_hat / t[:, [K.G_EPS1, K.G_EPS2]])
        nu = (-Jz1 - t[:, [K.G_K2]] * z2_hat + t[:, [K.G_NN_SIGN]] * nn
              - H * self.alpha)                                  # (60)
        b = t[:, K.G_B]
        generalized = np.stack([nu[:, 0] + nu[:, 1] / b, nu[:, 0] - nu[:, 1] / b], axis=-1)
        u_cmd = np.where(t[:, [K.G_GENERALIZED]] != 0.0, generalized, nu)
        self._adapt(xi, z2_hat, H, dt)
        ig = t[:, K.G_IG00:K.G_IG11 + 1].reshape(-1, 2, 2)
        return self._finish(u_cmd, z, z1, z_dot_hat, v_hat, z2_hat,
                            np.linalg.solve(ig, u_cmd[..., None])[..., 0])   # A u, A = IG^-1


CONTROLLER_CLASSES = {'proposed': ProposedController, 'comparison': ComparisonController}


def build_gains(params, kind):
    """Return the validated gain set of law ``kind`` from dotted parameters."""
    return (ProposedGains if kind == 'proposed' else ComparisonGains).from_params(params)


def build_controller(params, rho, theta, kind=None, compiled=None):
    """
    Build the configured controller for N followers from dotted parameters.

    Parameters
    ----------
    params : mapping
        One node's parameter view, dotted names (``controller``, ``voltage_limit`` V,
        ``robot.*`` SI units, ``rbf.*`` (:class:`.rbf.RBFBasis`), ``observer.*`` and the
        gains ``proposed.*`` or ``comparison.*``); each value is validated and a
        ``ValueError``/``KeyError`` names the parameter.
    rho : array_like, shape (N,)
        Formation distances, m (> 0).
    theta : array_like, shape (N,)
        Formation angles, rad (``|theta| < pi/2``, condition checked by
        :func:`.formation.validate_formation`).
    kind : str, optional
        ``proposed`` (33) or ``comparison`` (60)-(61); default ``params['controller']``.
    compiled : bool, optional
        Force the compiled kernel (True) or the numpy reference (False); default: the
        kernel when numba is available.

    Returns
    -------
    FormationController
        :class:`ProposedController` or :class:`ComparisonController`; its
        :meth:`~FormationController.step` takes poses (N, 3) and returns voltages (N, 2).

    """
    kind = str(params['controller']) if kind is None else kind
    if kind not in CONTROLLERS:
        raise ValueError(f"parameter 'controller' must be one of {CONTROLLERS}, not {kind!r}")
    gains = build_gains(params, kind)
    limit = float(_positive(params, 'voltage_limit'))
    return CONTROLLER_CLASSES[kind](gains, RobotParameters.from_params(params),
                                    RBFBasis.from_params(params),
                                    ObserverOptions.from_params(params), limit, rho, theta,
                                    compiled=compiled)
