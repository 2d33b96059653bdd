"""Pure validation functions of the nodes (supervision.validation), without ROS."""

import numpy as np
import pytest

from wmr_formation_ros.core.controllers import build_controller
from wmr_formation_ros.core.simulation import Scenario
from wmr_formation_ros.supervision import validation as check
from wmr_formation_ros.supervision.controller_state import reinitialize

S = 1_000_000_000


def test_quaternion_checks():
    assert check.yaw_of([0, 0, np.sin(0.3), np.cos(0.3)], 0.01, 'pose') == pytest.approx(0.6)
    with pytest.raises(ValueError, match='non-finite orientation'):
        check.yaw_of([np.nan] * 4, 0.01, 'pose')
    with pytest.raises(ValueError, match='non-finite orientation'):
        check.yaw_of([0, 0, np.inf, 1.0], 0.01, 'pose')
    with pytest.raises(ValueError, match='not a unit quaternion'):
        check.yaw_of([0, 0, 0, 1.05], 0.01, 'pose')
    with pytest.raises(ValueError, match='not a unit quaternion'):
        check.yaw_of([0, 0, 0, 0], 0.01, 'pose')
    assert check.yaw_of([0, 0, 0, 1.05], 0.1, 'pose') == 0.0


def test_stamp_frame_reference_and_timeout_checks():
    assert check.stamp_error(2 * S, S, 2 * S, S // 4) is None
    assert 'repeats' in check.stamp_error(S, S, 2 * S, S // 4)
    assert 'backwards' in check.stamp_error(S - 1, S, 2 * S, S // 4)
    assert 'future' in check.stamp_error(3 * S, None, 2 * S, S // 4)
    assert check.stamp_error(3 * S, None, 0, S // 4) is None   # sim time not started
    assert check.frame_error('world', 'world', 'pose') is None
    assert 'odom' in check.frame_error('odom', 'world', 'pose')
    assert 'no leader reference' in check.reference_error(S, None, S // 2)
    assert check.reference_error(S, S - S // 4, S // 2) is None
    assert 'stale' in check.reference_error(2 * S, S, S // 2)
    assert check.timeout_error(S, S // 2, S // 2, 'pose') is None
    assert 'pose timeout' in check.timeout_error(S + 1, S // 2, S // 2, 'pose')


def test_burst_log_once_per_burst_then_throttled():
    log = check.BurstLog(1.0)
    assert log.reject(0)
    assert not log.reject(S // 2)
    assert log.reject(S)           # throttled repeat within a long burst
    assert log.accept() == 3
    assert log.reject(S + 1)       # a new burst is reported at once
    assert log.accept() == 1 and log.accept() == 0


def _view(**changes):
    view = dict(Scenario.load(1).follower_params('follower_1'))
    view.update({'pose_timeout': 0.5, 'reference_timeout': 0.5, 'max_future_stamp': 0.25,
                 'quaternion_tolerance': 0.01, 'hardware_voltage_limit': 24.0,
                 'formation.transition_time': 3.0, 'allow_condition_55_violation': False})
    view.update(changes)
    return view


@pytest.mark.parametrize('changes, message', [
    ({'voltage_limit': 30.0}, "'hardware_voltage_limit'"),
    ({'pose_timeout': 0.0}, "'pose_timeout'"),
    ({'reference_timeout': -1.0}, "'reference_timeout'"),
    ({'formation.transition_time': 0.0}, "'formation.transition_time'"),
    ({'quaternion_tolerance': 1.5}, "'quaternion_tolerance'"),
    ({'controller': 'pid'}, "'controller'"),
    ({'formation.theta': 1.56}, "'formation.theta'"),
    ({'formation.rho': -1.0}, "'formation.rho'"),
    ({'proposed.omega': [0.5, 0.5]}, 'condition (55)'),
    ({'proposed.k_p': [3.0, 3.0]}, 'condition (55)'),   # k_p - 1 < lambda_p (tuned 3.44)
])
def test_invalid_follower_parameters_are_refused(changes, message):
    with pytest.raises(ValueError) as info:
        check.check_follower_parameters(_view(**changes))
    assert message in str(info.value)


def test_condition_55_violation_can_be_allowed_and_default_holds():
    assert check.check_follower_parameters(_view()) == []
    problems = check.check_follower_parameters(
        _view(**{'proposed.omega': [0.5, 0.5], 'allow_condition_55_violation': True}))
    assert problems and 'Omega' in problems[0]
    paper = dict(Scenario.load(1, 'paper').follower_params('follower_1'))
    assert paper['allow_condition_55_violation'] is True   # config/paper.yaml
    assert check.check_condition_55(paper)   # violated via omega, allowed


def test_formation_path_check():
    check.check_formation_path([[1.0, 0.0], [1.5, 0.5]])
    with pytest.raises(ValueError, match='transition'):
        check.check_formation_path([[1.0, 0.0], [1.0, 1.565]])


def test_voltage_command_checks_and_clamp():
    assert check.check_voltage_command([1.0, 2.0]) is None
    assert 'expected 2' in check.check_voltage_command([1.0])
    assert 'non-finite' in check.check_voltage_command([np.nan, 0.0])
    np.testing.assert_array_equal(check.clamp_voltages([30.0, -np.inf], 24.0), [24.0, 0.0])


def test_reinitialize_restarts_the_observer_on_the_measurement():
    view = _view(**{'observer.initialization': 'zero'})
    ctrl = build_controller(view, [1.5], [-0.78])
    pose = np.array([[1.0, 2.0, 0.3]])
    ctrl.step(pose, np.zeros(2), np.zeros(2), np.zeros(2), 0.0)
    ctrl.w[:] = 0.7
    reinitialize(ctrl, pose + 0.5)
    out = ctrl.step(pose + 0.5, np.zeros(2), np.zeros(2), np.zeros(2), 0.0)
    np.testing.assert_array_equal(out.z_dot_hat, 0.0)   # no peaking
    np.testing.assert_allclose(ctrl.observer.pi1, out.z)
    assert np.all(ctrl.w == 0.7)   # adaptation kept
