"""
A follower's parameter changes without DDS (issue #20): what may change, and what it does.

The rules of :mod:`wmr_formation_ros.supervision.parameter_changes` on the parameters of
Scenario 1's first follower: which names change the formation or rebuild the controller,
the validation of a change, its refusal while armed, and how an accepted change is
installed (controller state kept, formation jump or smooth change, log lines).
"""

import numpy as np
import pytest

from wmr_formation_ros.core.formation_schedule import FormationSchedule
from wmr_formation_ros.core.simulation import Scenario
from wmr_formation_ros.supervision import parameter_changes as pc
from wmr_formation_ros.supervision.log_lines import LogLevel
from wmr_formation_ros.supervision.supervisor import FollowerSupervisor, SafetyLimits

MS = 1_000_000
SAFETY = {'pose_timeout': 0.5, 'reference_timeout': 0.5, 'formation.transition_time': 3.0,
          'hardware_voltage_limit': 24.0, 'max_future_stamp': 0.25,
          'quaternion_tolerance': 0.01, 'arm_ramp_time': 2.0, 'reference_jump': 0.05,
          'reapproach_speed': 0.5, 'resume_window': 1.0, 'allow_live_gain_changes': False}
LIMITS = SafetyLimits(pose_timeout_ns=500 * MS, reference_timeout_ns=500 * MS,
                      max_future_ns=250 * MS, period_ns=20 * MS)


@pytest.fixture(scope='module')
def view():
    params = dict(Scenario.load(1, 'corrected').follower_params('follower_1'), **SAFETY)
    params['voltage_limit'] = min(float(params['voltage_limit']), 24.0)
    return params


def supervisor(view, controlled_at=None):
    sup = FollowerSupervisor(LIMITS, view['formation.rho'], view['formation.theta'], 'world',
                             False, 0)
    sup.prev_stamp = controlled_at   # the stamp of the last controlled pose (None: none yet)
    return sup


def change(view, sup, **values):
    values = {k.replace('__', '.'): v for k, v in values.items()}
    candidate = dict(view, **values)
    return pc.plan_change(tuple(values), candidate, view['formation.rho'],
                          view['formation.theta'], sup.plan_formation), candidate


@pytest.mark.parametrize('names, formation, rebuild', [
    (['formation.rho'], True, False),
    (['formation.theta', 'formation.transition_time'], True, False),
    (['formation.transition_time'], False, True),
    (['proposed.k_p'], False, True),
    (['formation.rho', 'proposed.k_p'], True, True),
    (['voltage_limit'], False, True),
])
def test_which_names_change_the_formation_and_which_rebuild(view, names, formation, rebuild):
    sup = supervisor(view, controlled_at=10_000 * MS)
    values = {n: view[n] for n in names}
    if formation:
        values['formation.rho'] = view['formation.rho'] + 0.1
    candidate = dict(view, **values)
    result = pc.plan_change(tuple(names), candidate, view['formation.rho'],
                            view['formation.theta'], sup.plan_formation)
    assert pc.changes_formation(names) is formation and (result.plan is not None) is formation
    assert pc.needs_rebuild(names, result.plan) is rebuild
    assert (result.controller is not None) is rebuild and result.names == tuple(names)


def test_a_formation_change_is_a_jump_before_the_first_control_then_smooth(view):
    rho = view['formation.rho'] + 0.2
    jump, _ = change(view, supervisor(view), formation__rho=rho)
    assert jump.plan.jump and jump.plan.rho == pytest.approx(rho) and jump.controller is None
    smooth, _ = change(view, supervisor(view, controlled_at=10_000 * MS), formation__rho=rho)
    assert not smooth.plan.jump and smooth.plan.t0 == pytest.approx(10.0)
    assert smooth.plan.duration == pytest.approx(SAFETY['formation.transition_time'])


@pytest.mark.parametrize('values, match', [
    ({'formation.theta': 1.6}, 'theta'),                 # the target itself
    ({'proposed.k_p': [-1.0, 10.0]}, 'k_p'),             # the builder refuses it
    ({'pose_timeout': 5.0}, 'pose_timeout'),             # a safety bound
    ({'controller': 'pid'}, 'controller'),
])
def test_an_invalid_change_is_refused_with_the_name(view, values, match):
    candidate = dict(view, **values)
    with pytest.raises(ValueError, match=match):
        pc.plan_change(tuple(values), candidate, view['formation.rho'],
                       view['formation.theta'], supervisor(view, 10_000 * MS).plan_formation)


def test_a_formation_target_is_checked_before_its_path_is_planned(view):
    def plan(*_args):
        raise AssertionError('an unusable target was planned')

    candidate = dict(view, **{'formation.rho': 1.0, 'formation.theta': -1.56})
    with pytest.raises(ValueError, match="'formation.theta' makes J badly conditioned"):
        pc.plan_change(('formation.rho', 'formation.theta'), candidate, 1.0, 0.5, plan)


def test_a_refused_path_refuses_the_change(view):
    def plan(*_args):
        raise ValueError('formation transition passes an unusable formation: test')

    with pytest.raises(ValueError, match='formation transition'):
        pc.plan_change(('formation.rho',), dict(view, **{'formation.rho': 1.2}), 1.0, 0.5,
                       plan)


def test_only_an_armed_follower_refuses_locked_parameters_and_gains(view):
    candidate = dict(view, pose_timeout=0.3)
    assert pc.armed_refusal(('pose_timeout',), candidate, view, armed=False) is None
    refused = pc.armed_refusal(('pose_timeout',), candidate, view, armed=True)
    assert 'cannot change while armed' in refused
    gains = dict(view, **{'proposed.k_p': [1.0, 1.0]})
    assert 'allow_live_gain_changes' in pc.armed_refusal(('proposed.k_p',), gains, view, True)
    allowed = dict(view, allow_live_gain_changes=True)
    assert pc.armed_refusal(('proposed.k_p',), gains, allowed, True) is None
    rho = dict(view, **{'formation.rho': view['formation.rho'] + 0.1})
    assert pc.armed_refusal(('formation.rho',), rho, view, True) is None


def test_a_rebuilt_controller_keeps_the_state_and_logs_it(view):
    sup = supervisor(view, controlled_at=10_000 * MS)
    old, _ = pc.build(view, view['formation.rho'], view['formation.theta'])
    old.w[...] = 0.25   # some learnt NN weights
    accepted, _ = change(view, sup, voltage_limit=12.0)
    controller, lines = pc.apply_change(accepted, old, sup.schedule)
    assert controller is accepted.controller and controller.voltage_limit == 12.0
    np.testing.assert_array_equal(controller.w, old.w)
    assert lines == [(LogLevel.INFO, "parameters ['voltage_limit'] applied (state kept)")]


def test_a_formation_jump_sets_schedule_and_controller_a_smooth_one_only_the_schedule(view):
    rho, theta = view['formation.rho'], view['formation.theta']
    controller, _ = pc.build(view, rho, theta)
    sup = supervisor(view)
    jump, _ = change(view, sup, formation__rho=rho + 0.2)
    same, lines = pc.apply_change(jump, controller, sup.schedule)
    assert same is controller and lines == []
    assert float(controller.rho[0]) == pytest.approx(rho + 0.2)
    assert sup.schedule.sample(0.0)[0][0] == pytest.approx(rho + 0.2)
    sup = supervisor(view, controlled_at=10_000 * MS)
    smooth, _ = change(view, sup, formation__rho=rho + 0.4)
    schedule_before = FormationSchedule(rho, theta)
    same, lines = pc.apply_change(smooth, controller, sup.schedule)
    assert float(controller.rho[0]) == pytest.approx(rho + 0.2)   # the schedule moves it
    assert sup.schedule.sample(10.0)[0][0] == pytest.approx(schedule_before.sample(10.0)[0][0])
    assert sup.schedule.sample(20.0)[0][0] == pytest.approx(rho + 0.4)
    assert [line.text for line in lines] == [f'formation -> rho={rho + 0.4} theta={theta} '
                                             f'over 3.0 s']


def test_allowed_violations_of_condition_55_are_warnings_when_applied(view):
    lines = pc.condition_55_lines(['k_p too small'])
    assert lines == [(LogLevel.WARNING, 'condition (55) violated (allowed by '
                      "'allow_condition_55_violation'): k_p too small")]
    accepted = pc.ParameterChange(('robot.m_c',), warnings=('k_p too small',))
    controller, _ = pc.build(view, view['formation.rho'], view['formation.theta'])
    _, applied = pc.apply_change(accepted, controller, FormationSchedule(1.0, 0.5))
    assert applied == lines
