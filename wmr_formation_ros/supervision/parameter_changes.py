"""
What a follower does with a ``set_parameters`` request: the one home of those rules; no ROS.

The node converts the request's ``Parameter`` objects to plain values (the candidate
view: the parameters in force with the new values) and asks :func:`plan_change` and
:func:`armed_refusal` whether to accept it; an accepted :class:`ParameterChange` is
installed by :func:`apply_change` once rclpy set the values.

Which parameters may change, and what a change does:

* ``formation.rho``/``formation.theta`` (:data:`FORMATION_KEYS`), alone or with
  ``formation.transition_time``: allowed while armed; the formation schedule applies it
  (a jump before the first controlled pose, else a quintic over the transition time whose
  whole path is validated, :func:`plan_formation`); no new controller;
* ``formation.transition_time`` alone: allowed while armed; the next formation change
  uses it (the controller is rebuilt, its state kept, as for any other parameter);
* the control law (``controller``) and its gains and model (:func:`.validation.is_gain`):
  refused while armed unless ``allow_live_gain_changes``; a rebuilt controller whose state
  is carried over (:func:`apply_change`);
* the time-outs, tolerances and arming limits (:data:`.validation.LOCKED_WHILE_ARMED`):
  refused while armed; a rebuilt controller, and the node reads the supervisor's limits
  again;
* ``voltage_limit``: only lowered while armed; a rebuilt controller;
* anything else: allowed; a rebuilt controller (:func:`needs_rebuild`).

Every change is validated first as at start-up
(:func:`.validation.check_follower_parameters`, with condition (55) of the paper: its
allowed violations are warnings); a formation change is also checked as a target and
along its path.  The bounds themselves (:data:`.validation.UPPER`,
:data:`.validation.LOCKED_WHILE_ARMED`, :func:`.validation.armed_change_error`) stay in
:mod:`.validation` with the other input checks, which docs/hardware.md's table mirrors.
"""

from dataclasses import dataclass

import numpy as np

from . import log_lines
from . import validation as check
from .controller_state import transfer_state
from ..core.controllers import build_controller
from ..core.formation_schedule import FormationSchedule
from ..core.timing import to_s

FORMATION_KEYS = ('formation.rho', 'formation.theta')
SCHEDULE_KEYS = FORMATION_KEYS + ('formation.transition_time',)


def changes_formation(names):
    """Return whether a parameter change of ``names`` changes the formation vector."""
    return any(name in FORMATION_KEYS for name in names)


def needs_rebuild(names, plan):
    """
    Return whether a parameter change of ``names`` needs a new controller.

    A change of the formation vector alone (with its ``plan``, or of the transition
    time) is applied by the schedule; anything else rebuilds the controller (its
    state is carried over, :mod:`.controller_state`).
    """
    return plan is None or any(name not in SCHEDULE_KEYS for name in names)


def build(view, rho, theta):
    """
    Validate a follower's parameter view and build its controller at ``(rho, theta)``.

    Returns ``(controller, warnings)``: the allowed violations of condition (55).
    Raises ValueError (or KeyError, TypeError) naming the parameter and the rule.
    """
    warnings = check.check_follower_parameters(view)
    return build_controller(view, [rho], [theta]), warnings


def condition_55_lines(problems):
    """Return the warning :class:`~.log_lines.LogLine` of each allowed violation of (55)."""
    return [log_lines.warning(f'condition (55) violated (allowed by '
                              f"'allow_condition_55_violation'): {problem}")
            for problem in problems]


@dataclass(frozen=True)
class FormationPlan:
    """A runtime change of the formation vector: at once (``jump``) or smooth."""

    rho: float
    theta: float
    coeffs: np.ndarray = None   # (6, 2) quintic of the smooth change, None: jump
    t0: float = None            # s, start of the change (stamp of the last pose)
    duration: float = None      # s

    @property
    def jump(self):
        """Whether the formation is set at once (nothing controlled yet)."""
        return self.coeffs is None


def plan_formation(schedule, prev_stamp_ns, rho, theta, duration):
    """
    Plan a change to ``(rho, theta)`` over ``duration`` s; ValueError if unusable.

    ``schedule`` is the :class:`~..core.formation_schedule.FormationSchedule` in force,
    ``prev_stamp_ns`` the stamp of the last controlled pose (None: nothing controlled
    yet, the change is a jump).  Afterwards a smooth (quintic) change starting at that
    stamp, whose whole path is validated (:func:`~.validation.check_formation_path`).
    Changes nothing.
    """
    rho, theta = float(rho), float(theta)
    if prev_stamp_ns is None:
        return FormationPlan(rho, theta)
    duration = float(duration)
    t0 = to_s(prev_stamp_ns)
    coeffs = schedule.plan(rho, theta, t0, duration)
    check.check_formation_path(FormationSchedule.path(coeffs, duration))
    return FormationPlan(rho, theta, coeffs, t0, duration)


def apply_formation(schedule, plan):
    """Install a :class:`FormationPlan` in ``schedule`` (a jump or the smooth change)."""
    if plan.jump:
        schedule.jump(plan.rho, plan.theta)
    else:
        schedule.apply(plan.coeffs, plan.rho, plan.theta, plan.t0, plan.duration)


@dataclass(frozen=True)
class ParameterChange:
    """An accepted ``set_parameters`` waiting to be applied (validated beforehand)."""

    names: tuple
    controller: object = None   # the rebuilt controller, None: keep the current one
    plan: FormationPlan = None  # the formation change, None: no change
    warnings: tuple = ()        # allowed violations of condition (55)


def plan_change(names, candidate, rho, theta, plan):
    """
    Validate a change of ``names`` and prepare it; raise ValueError/KeyError if refused.

    Parameters
    ----------
    names : sequence of str
        The parameters the request sets.
    candidate : mapping
        Every parameter as it would be after the change (plain values).
    rho, theta : float
        The formation vector of the controller in force (m, rad): a rebuilt controller
        starts there, the schedule moves it.
    plan : callable
        ``plan(rho, theta, duration)`` -> :class:`FormationPlan`, the supervisor's
        :meth:`~.supervisor.FollowerSupervisor.plan_formation` (ValueError if unusable).

    Returns
    -------
    ParameterChange
        The rebuilt controller (when :func:`needs_rebuild`), the formation plan (when
        :func:`changes_formation`) and the warnings to log when it is applied.

    """
    names = tuple(names)
    formation = None
    if changes_formation(names):
        check.check_follower_parameters(candidate)   # the target itself
        formation = plan(candidate['formation.rho'], candidate['formation.theta'],
                         candidate['formation.transition_time'])
    controller = None
    if needs_rebuild(names, formation):
        controller, warnings = build(candidate, rho, theta)
    else:
        warnings = check.check_follower_parameters(candidate)
    return ParameterChange(names, controller, formation, tuple(warnings))


def armed_refusal(names, candidate, current, armed):
    """
    Return why a valid change of ``names`` is refused in this state, else None.

    While ``armed`` the rules of :func:`~.validation.armed_change_error` apply
    (``current``: the view in force, its ``allow_live_gain_changes`` decides about the
    gains); a disarmed follower takes every valid change.
    """
    if not armed:
        return None
    return check.armed_change_error(current, {n: candidate[n] for n in names},
                                    allow_gains=current['allow_live_gain_changes'])


def apply_change(change, controller, schedule):
    """
    Install an accepted :class:`ParameterChange`; return the controller and log lines.

    A rebuilt controller takes over the state of ``controller`` (the observer's unless
    an observer parameter changed, :func:`~.controller_state.transfer_state`); a
    formation plan goes to ``schedule``, and a jump is set on the controller too.
    Returns ``(controller in force, [LogLine])``.
    """
    lines = condition_55_lines(change.warnings)
    if change.controller is not None:
        kept = transfer_state(controller, change.controller, change.names)
        controller = change.controller
        lines.append(log_lines.info(f'parameters {list(change.names)} applied '
                                    f'({"state kept" if kept else "controller restarted"})'))
    plan = change.plan
    if plan is not None:
        apply_formation(schedule, plan)
        if plan.jump:
            controller.set_formation(plan.rho, plan.theta)
        else:
            lines.append(log_lines.info(f'formation -> rho={plan.rho} theta={plan.theta} '
                                        f'over {plan.duration} s'))
    return controller, lines
