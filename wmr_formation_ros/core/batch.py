"""
Batched closed loop: many runs (gain candidates, scenarios, perturbed plants) as one.

A :class:`Member` is one complete run of one team: the parameter views of its
simulator, leader and followers, its controller law, and what perturbs it (plant
coefficients, sensor noise, pose delay and drop).  :func:`run` stacks the robots
of all members into one batch of robots with per-robot gains, plants and leader
references, and integrates them with the compiled kernel
(:func:`.kernel.run_batch`), robots in parallel over the cores, in blocks of
control steps.  Robots of different members never interact, so every member's
result equals its own separate run bit for bit (tested).  Robots of one member
interact only through the safety filter (``safety.*``): such teams run in the
coupled kernel (:func:`.kernel.run_team`, members in parallel), where each follower
hears its team-mates' measured poses.  Scheduled formation changes
(``formation.changes.*``) are precomputed per step and robot.

Per control step ``k`` of a robot (``t_k = k T_c``): the sensor measures the true
pose with the member's seeded noise (yaw through a quaternion, as a PoseStamped
carries it); the controller sees the measurement and leader reference of step
``k - delay`` (poses dropped with the member's probability are not seen: the
wheels keep the last command); the plant holds the voltages for one period.
"""

from dataclasses import dataclass, field
import functools
import math

import numpy as np

from . import kernel as K
from .controllers import build_controller
from .formation_schedule import sample_formation, ScheduledChanges
from .leader import build_leader
from .model import RobotParameters
from .plant import plant_coefficients, PlantOptions, SensorOptions, substeps
from .safety import SafetyOptions
from .timing import to_ns

BLOCK_STEPS = 512


@dataclass
class Member:
    """
    One run of one team in a batch.

    Parameters
    ----------
    simulator, leader : dict
        Dotted parameters as the plant simulator and the virtual leader see them.
    followers : list of dict
        One parameter view per follower (its gains and ``formation.*``).
    initial_poses : numpy.ndarray, (N, 3)
    kind : str, optional
        Law of every follower (default: each view's ``controller``).
    plant : numpy.ndarray, (N, kernel.N_PLANT), optional
        Plant coefficient rows (default from ``simulator``'s ``robot.*``/``plant.*``).
    seed : int, optional
        Sensor seed (default ``sensor.seed``).
    noise_scale : float
        Factor on the sensor noise standard deviations.
    delay_steps : int
        Control periods between a measurement and its use by the controller.
    drop_probability : float
        Probability that a pose is lost (independently per robot and step).
    tag : object
        Anything that identifies the member for the caller.

    """

    simulator: dict
    leader: dict
    followers: list
    initial_poses: np.ndarray
    kind: str = None
    plant: np.ndarray = None
    seed: int = None
    noise_scale: float = 1.0
    delay_steps: int = 0
    drop_probability: float = 0.0
    tag: object = None
    names: list = field(default_factory=list)

    @classmethod
    def from_scenario(cls, scenario, kind=None, **kwargs):
        """Build a member that runs ``scenario`` (:class:`.simulation.Scenario`) as configured."""
        return cls(scenario.simulator_params(), scenario.leader_params(),
                   [scenario.follower_params(n) for n in scenario.robots],
                   scenario.initial_poses(), kind=kind, names=list(scenario.robots), **kwargs)

    @property
    def n(self):
        """Return the number of followers."""
        return len(self.followers)


def _leader_key(params):
    return tuple(sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in params.items()
                        if k.startswith(('leader.', 'robot.', 'plant.'))))


@functools.lru_cache(maxsize=64)
def _leader_reference(key, period_ns, steps):
    """``(ref (steps, 6), full (steps, 9))`` of a leader: z_d, derivatives; p, p_dot, p_ddot."""
    leader = build_leader(dict(key))
    full = leader.trajectory(np.arange(steps) * period_ns * 1e-9)
    ref = np.ascontiguousarray(full[:, [0, 1, 3, 4, 6, 7]])
    ref.setflags(write=False)
    full.setflags(write=False)
    return ref, full


def leader_reference(params, period_ns, steps):
    """Precomputed reference of the leader configured by ``params`` (cached)."""
    return _leader_reference(_leader_key(params), period_ns, steps)


@dataclass
class BatchResult:
    """Accumulated metrics and final state of every robot of a batch."""

    members: list
    offsets: np.ndarray        # (M + 1,) first robot of each member
    acc: np.ndarray            # (R, kernel.N_ACC)
    w: np.ndarray              # (R, 2, l) final weights
    alpha: np.ndarray          # (R, 2) final alpha_M
    period: float
    steps: int
    series: dict = None        # with record=True: see run()
    coupled: np.ndarray = None  # (R,) bool: robot ran in the coupled kernel (run_team)
    formation: np.ndarray = None   # (S, R, 6) formation rows (S = 1: constant)

    def robots(self, m):
        """Slice of member ``m``'s robots."""
        return slice(self.offsets[m], self.offsets[m + 1])

    def robot_metrics(self):
        """
        Per-robot metrics (dict of (R,) arrays).

        ``rms_e1``, ``rms_e2`` (62) and ``rms_u1``, ``rms_u2`` (63, applied) over the
        whole run; ``rms_e_window``/``max_e_window`` of ``||e||`` from the transient
        window start; ``rms_e_last``/``max_e_last`` over the last window;
        ``max_abs_u_commanded_late`` after the command window start;
        ``saturated_share``: periods whose command exceeded the limit / periods;
        ``settling_time_s`` (NaN if never); ``diverged`` (bool); for robots of coupled
        teams (NaN otherwise): ``min_pair_distance`` (m, true distance to the nearest
        team-mate over the run until it diverged),
        ``safety_filtered_share`` and ``safety_braking_share`` (periods the filter
        changed the command / braked, per period), ``min_safety_margin`` (m, smallest
        ``|c_i - c_j| - (D + 2 l)`` the filter saw; inf when none was in range);
        ``max_recovery_s``: the longest time from the start and from the end of each
        formation change until ``||e||`` was below ``kernel.RECOVERY_ERROR`` (2 cm),
        inf if it was not at the end.
        """
        a = self.acc
        steps = np.maximum(a[:, K.A_STEPS], 1.0)
        last_above = a[:, K.A_LAST_ABOVE]
        done = a[:, K.A_STEPS]
        settle = np.where(last_above < 0, 0.0, (last_above + 1) * self.period)
        settle = np.where(last_above + 1 >= done, np.nan, settle)
        diverged = a[:, K.A_DIVERGED] != 0.0
        out = {
            'rms_e1': np.sqrt(a[:, K.A_SUM_E1] / steps),
            'rms_e2': np.sqrt(a[:, K.A_SUM_E2] / steps),
            'rms_u1': np.sqrt(a[:, K.A_SUM_U1] / steps),
            'rms_u2': np.sqrt(a[:, K.A_SUM_U2] / steps),
            'max_abs_u_applied': a[:, K.A_MAX_U].copy(),
            'max_abs_u_commanded': a[:, K.A_MAX_UCMD].copy(),
            'max_abs_u_commanded_late': a[:, K.A_MAX_UCMD_LATE].copy(),
            'rms_e_window': np.sqrt(a[:, K.A_SUM_E_WIN] / np.maximum(a[:, K.A_N_WIN], 1.0)),
            'max_e_window': a[:, K.A_MAX_E_WIN].copy(),
            'rms_e_last': np.sqrt(a[:, K.A_SUM_E_LAST] / np.maximum(a[:, K.A_N_LAST], 1.0)),
            'max_e_last': a[:, K.A_MAX_E_LAST].copy(),
            'max_w1_norm': a[:, K.A_MAX_W1].copy(),
            'max_w2_norm': a[:, K.A_MAX_W2].copy(),
            'saturated_share': a[:, K.A_SATURATED] / steps,
            'rms_velocity_estimation_error': np.sqrt(a[:, K.A_SUM_VEL_ERR] / steps),
            'settling_time_s': settle,
            'final_alpha_m1': self.alpha[:, 0].copy(),
            'final_alpha_m2': self.alpha[:, 1].copy(),
            'diverged': diverged,
        }
        for key, value in out.items():   # a diverged robot has no meaningful figures
            if key != 'diverged':
                value[diverged] = np.inf
        # teams that hear each other (run(..., distances=True) or a follower's safety filter)
        coupled = self.coupled if self.coupled is not None else np.zeros(len(a), dtype=bool)
        out['min_pair_distance'] = np.where(coupled, a[:, K.A_MIN_DIST], np.nan)
        out['safety_filtered_share'] = np.where(coupled, a[:, K.A_SAFE_FILTERED] / steps, np.nan)
        out['safety_braking_share'] = np.where(coupled, a[:, K.A_SAFE_BRAKING] / steps, np.nan)
        out['min_safety_margin'] = np.where(coupled, a[:, K.A_MIN_MARGIN], np.nan)
        # longest time to be back within 2 cm after the start or a formation change's end;
        # inf when the robot was still out at the end of the run
        waiting = a[:, K.A_RECOVER_FROM] >= 0.0
        out['max_recovery_s'] = np.where(waiting, np.inf,
                                         np.maximum(a[:, K.A_MAX_RECOVERY], 0.0) * self.period)
        out['max_recovery_s'][diverged] = np.inf
        return out


def _row(ctrl, pos):
    """Robot ``pos`` of a built controller as a one-robot controller (its rows only)."""
    one = type(ctrl)(ctrl.gains, ctrl.nominal, ctrl.rbf, _ObserverView(ctrl), ctrl.voltage_limit,
                     ctrl.rho[pos:pos + 1], ctrl.theta[pos:pos + 1],
                     table=ctrl.table[pos:pos + 1], inv_width_sq=ctrl.inv_width_sq[pos:pos + 1])
    return one


class _ObserverView:
    def __init__(self, ctrl):
        obs = ctrl.observer
        self.discretization = obs.discretization
        self.initialization = obs.initialization
        self.velocity_limit = obs.velocity_limit


def _member_arrays(member, period_ns, steps):
    sim = member.simulator
    views = member.followers
    # followers with the same gains share one controller build (large replicated teams)
    reps, groups = [], []
    for j, view in enumerate(views):
        stripped = {k: x for k, x in view.items() if not k.startswith('formation.')}
        for rep, idx in zip(reps, groups):
            if rep == stripped:
                idx.append(j)
                break
        else:
            reps.append(stripped)
            groups.append([j])
    ctrls = []
    for idx in groups:
        view = views[idx[0]]
        ctrls.append((idx, build_controller(view, [float(views[j]['formation.rho']) for j in idx],
                                            [float(views[j]['formation.theta']) for j in idx],
                                            member.kind)))
    if len(ctrls) == 1:
        ctrls = [ctrls[0][1]]
    else:  # one-robot controllers in follower order
        order = {j: (c, pos) for idx, c in ctrls for pos, j in enumerate(idx)}
        ctrls = [_row(*order[j]) for j in range(len(views))]
    plant_opts = PlantOptions.from_params(sim)
    coeffs = (plant_coefficients(RobotParameters.from_params(sim), plant_opts, member.n)
              if member.plant is None else np.asarray(member.plant, dtype=float))
    sensor = SensorOptions.from_params(sim)
    scale = np.array([sensor.position_noise_std, sensor.position_noise_std,
                      sensor.heading_noise_std]) * member.noise_scale
    ref, full = leader_reference(member.leader, period_ns, steps)
    changes = [ScheduledChanges.from_params(view) for view in views]
    form = None
    if any(len(c) for c in changes):   # the formation of every step (formation.changes.*)
        times = np.arange(steps) * period_ns * 1e-9
        form = np.stack([sample_formation(float(view['formation.rho']),
                                          float(view['formation.theta']), c, times)
                         for view, c in zip(views, changes)], axis=1)
    safety = np.array([SafetyOptions.from_params(view).row(RobotParameters.from_params(view))
                       for view in views])
    return ctrls, plant_opts, coeffs, sensor, scale, ref, full, form, safety


def run(members, duration, windows=(5.0, 1.0, 20.0), record=False, block=BLOCK_STEPS,
        progress=None, parallel=None, distances=False):
    """
    Integrate every member's closed loop for ``duration`` seconds in one batch.

    Parameters
    ----------
    members : list of Member
        All must share the control period, plant integrator/step and RBF basis size.
    duration : float
        s, simulated time of every member.
    windows : tuple of float, or array_like (M, 3)
        ``(t_window, t_command, last)``: s from which ``||e||`` is accumulated into
        ``rms_e_window``/``max_e_window``, s after which the command peak is
        ``max_abs_u_commanded_late``, and the length (s) of the last window; one
        triple for all or one per member.
    record : bool
        Keep every time series (for figures; memory grows with steps x robots).
    block : int
        Control steps per kernel call (noise is drawn per block).
    progress : callable, optional
        ``progress(total_steps)`` returning an object with ``update(n)``, ``close()``.
    parallel : bool, optional
        Robots (coupled teams: members) in parallel threads (default: with 32 robots
        or more).
    distances : bool
        Track every robot's true distance to its nearest team-mate even in teams
        without the safety filter (``min_pair_distance``).

    Returns
    -------
    BatchResult
        With ``record``, ``series`` holds ``pose``, ``pose_measured`` (steps, R, 3),
        the kernel's two-component series (``u``, ``u_commanded``, ``e_measured``,
        ``z_dot_hat``, ``v_hat``, ``w_norm``, ``alpha_m``, ``error_signal``, ``v``:
        (steps, R, 2)), ``leader`` (steps, M, 9), ``formation`` (steps, R, 6: rho,
        theta and their rates at every step); coupled teams add (steps, R)
        ``safety_status`` (``kernel.SAFETY_*``; -1 without the filter, NaN when the
        controller did not run), ``safety_margin``, ``safety_wall_margin`` (m) and
        ``min_distance`` (m, true distance to the nearest team-mate).

    Followers with ``formation.changes.*`` change their formation at those times
    (:class:`.formation_schedule.ScheduledChanges`, the follower node's schedule);
    the controller of step ``k`` sees the formation of the step it measures.  When
    any follower has ``safety.enabled`` (or with ``distances``), the batch runs the
    coupled kernel (:func:`.kernel.run_team`: each follower hears its team-mates'
    measured poses and filters its voltages); robots without the filter run the
    same arithmetic as in the uncoupled kernel, bit for bit.

    """
    if not members:
        raise ValueError('a batch needs at least one member')
    sim0 = members[0].simulator
    period_ns = to_ns(float(sim0['control_period']))
    period = period_ns * 1e-9
    if not duration > 0.0 or not math.isfinite(duration):
        raise ValueError(f'duration must be positive and finite, got {duration}')
    steps = int(round(duration * 1e9 / period_ns))
    parts = [_member_arrays(m, period_ns, steps) for m in members]
    opts0 = parts[0][1]
    for m, part in zip(members, parts):
        if to_ns(float(m.simulator['control_period'])) != period_ns:
            raise ValueError('all members of a batch must share control_period')
        if (part[1].integrator, part[1].dt) != (opts0.integrator, opts0.dt):
            raise ValueError('all members of a batch must share plant.integrator and plant.dt')
    rbf = parts[0][0][0].rbf
    for part in parts:
        for c in part[0]:
            if c.rbf.size != rbf.size or c.rbf.mode != rbf.mode \
                    or not np.array_equal(c.rbf.centers, rbf.centers):
                raise ValueError('all members of a batch must share the RBF centres and input')
    counts = np.array([m.n for m in members])
    offsets = np.concatenate([[0], np.cumsum(counts)])
    n = int(offsets[-1])
    table = np.concatenate([c.table for part in parts for c in part[0]])
    inv_width = np.ascontiguousarray(np.concatenate([c.inv_width_sq for part in parts
                                                     for c in part[0]]))
    form = np.ones((n, K.N_FORM_BATCH))
    form[:, :K.N_FORM] = np.concatenate([c.form for part in parts for c in part[0]])
    form[:, 2:K.N_FORM] = 0.0   # constant formations (settled)
    if any(part[7] is not None for part in parts):   # scheduled formation changes
        rows = np.empty((steps,) + form.shape)
        for m, part in enumerate(parts):
            sl = slice(offsets[m], offsets[m + 1])
            if part[7] is None:
                rows[:, sl] = form[sl]
            else:
                rows[:, sl, :K.N_FORM] = part[7]
                rows[:, sl, K.F_SETTLED] = ~np.any(part[7][:, :, 2:] != 0.0, axis=2)
        form = rows
    else:
        form = form[None]
    safety = np.ascontiguousarray(np.concatenate([part[8] for part in parts]))
    coupled = bool(distances) or bool(np.any(safety[:, K.SAFE_ENABLED] != 0.0))
    coeffs = np.ascontiguousarray(np.concatenate([part[2] for part in parts]))
    noise_scale = np.concatenate([np.tile(part[4], (m.n, 1)) for m, part in zip(members, parts)])
    world = np.repeat(np.arange(len(members)), counts)
    ref = np.ascontiguousarray(np.stack([part[5] for part in parts], axis=1))
    delay = np.repeat([int(m.delay_steps) for m in members], counts).astype(np.int64)
    if np.any(delay < 0):
        raise ValueError('delay_steps must be non-negative')
    win = np.broadcast_to(np.asarray(windows, dtype=float), (len(members), 3))
    win_steps = np.empty((len(members), 3))
    win_steps[:, 0] = np.round(win[:, 0] / period)
    win_steps[:, 1] = np.round(win[:, 1] / period)
    win_steps[:, 2] = steps - np.round(win[:, 2] / period)
    win_steps = np.repeat(win_steps, counts, axis=0)
    p = np.ascontiguousarray(np.concatenate([m.initial_poses for m in members]), dtype=float)
    v = np.zeros((n, 2))
    u_hold = np.zeros((n, 2))
    dt_acc = np.zeros(n)
    hist = np.zeros((n, int(delay.max()) + 1, 3))
    state = np.zeros((n, K.N_STATE))
    state[:, K.S_ALPHA:K.S_ALPHA + 2] = np.concatenate([c.alpha for part in parts
                                                        for c in part[0]])
    flags = np.zeros((n, 2), dtype=np.bool_)
    w = np.zeros((n, 2, rbf.size))
    inp = np.zeros((n, K.N_IN))
    out = np.zeros((n, K.N_OUT))
    acc = np.zeros((n, K.N_ACC))
    acc[:, K.A_LAST_ABOVE] = -1.0
    acc[:, K.A_MIN_DIST] = np.inf
    acc[:, K.A_MIN_MARGIN] = np.inf
    acc[:, K.A_RECOVER_FROM] = 0.0   # the start counts as a change
    acc[:, K.A_MAX_RECOVERY] = -1.0
    t_plant = np.zeros(n)
    nsub, sub_dt = substeps(period, opts0.dt)
    rk4 = opts0.integrator == 'rk4'
    rngs = [np.random.default_rng(int(m.simulator['sensor.seed']) if m.seed is None
                                  else int(m.seed)) for m in members]
    drop_rngs = [np.random.default_rng([int(m.seed or 0), 7919]) if m.drop_probability > 0
                 else None for m in members]
    if record:
        rec_pose = np.empty((steps, n, 3))
        rec_meas = np.empty((steps, n, 3))
        rec2 = np.empty((K.N_SERIES2, steps, n, 2))
    else:
        rec_pose = rec_meas = np.empty((1, 1, 3))
        rec2 = np.empty((K.N_SERIES2, 1, 1, 2))
    parallel = n >= 32 if parallel is None else parallel
    fn = K.batch_function(parallel)
    team = ()
    if coupled:
        fn = K.team_function(parallel)
        mates = max(int(counts.max()) - 1, 1)
        rec_safe = (np.full((K.N_SERIES_SAFE, steps, n), np.nan) if record
                    else np.empty((K.N_SERIES_SAFE, 1, 1)))
        team = (offsets.astype(np.int64), safety, np.full((n, mates, 4), np.nan),
                np.zeros((n, mates, 4)), np.zeros(n, dtype=np.int64), np.zeros((n, K.N_INFO)),
                rec_safe)
    ticker = progress(steps) if progress else None
    for k0 in range(0, steps, block):
        k1 = min(steps, k0 + block)
        noise = np.concatenate([rng.standard_normal((k1 - k0, m.n, 3))
                                for m, rng in zip(members, rngs)], axis=1)
        drop = np.zeros((k1 - k0, n), dtype=np.bool_)
        for m, drng, o in zip(members, drop_rngs, offsets):
            if drng is not None:
                drop[:, o:o + m.n] = drng.random((k1 - k0, m.n)) < m.drop_probability
        fn(k0, k1, period, nsub, sub_dt, rk4, t_plant, world, ref, noise, noise_scale, delay,
           drop, table, form, rbf.centers, inv_width, rbf.code, coeffs, p, v, u_hold,
           dt_acc, hist, state, flags, w, inp, out, win_steps, acc, record, rec_pose,
           rec_meas, rec2, *team)
        if ticker is not None:
            ticker.update(k1 - k0)
    if ticker is not None:
        ticker.close()
    alpha = state[:, K.S_ALPHA:K.S_ALPHA + 2].copy()
    result = BatchResult(list(members), offsets, acc, w, alpha, period, steps,
                         coupled=np.full(n, coupled), formation=form)
    if record:
        names = ('u', 'u_commanded', 'e_measured', 'z_dot_hat', 'v_hat', 'w_norm', 'alpha_m',
                 'error_signal', 'v')
        series = {name: rec2[i] for i, name in enumerate(names)}
        series.update(pose=rec_pose, pose_measured=rec_meas,
                      leader=np.stack([part[6] for part in parts], axis=1),
                      t=np.arange(steps) * period_ns * 1e-9,
                      formation=np.broadcast_to(form[:, :, :K.N_FORM],
                                                (steps,) + (n, K.N_FORM)))
        if coupled:
            rec_safe = team[-1]
            series.update(safety_status=rec_safe[K.RS_STATUS],
                          safety_margin=rec_safe[K.RS_MARGIN],
                          safety_wall_margin=rec_safe[K.RS_WALL],
                          min_distance=rec_safe[K.RS_DISTANCE])
        result.series = series
    return result
