"""
The shipped default keeps the paper's promise (issue targets), and what makes it so.

Full-length runs of the default variant (config/tuned.yaml) through the batched kernel;
and the property of the ``body_velocity`` network input that the derivation in
docs/paper_notes.md (item 15) rests on.
"""

import numpy as np
import pytest

from wmr_formation_ros.core import batch
from wmr_formation_ros.core.controllers import build_controller
from wmr_formation_ros.core.simulation import Scenario

TRANSIENT = {1: 5.0, 2: 5.0, 3: 40.0}


@pytest.fixture(scope='module')
def default_runs():
    members = [batch.Member.from_scenario(Scenario.load(s, 'default'), 'proposed', tag=s)
               for s in (1, 2, 3)]
    res = batch.run(members, 125.66, windows=[(TRANSIENT[s], 1.0, 20.0) for s in (1, 2, 3)])
    met = res.robot_metrics()
    return {s: {k: v[res.robots(m)] for k, v in met.items()} for m, s in enumerate((1, 2, 3))}


@pytest.mark.parametrize('scenario', [1, 2, 3])
def test_default_formation_holds_after_the_transient(default_runs, scenario):
    """||e|| < 0.1 m from 5 s (40 s in Scenario 3) to the end, every follower."""
    m = default_runs[scenario]
    assert not m['diverged'].any()
    assert np.all(m['max_e_window'] < 0.1), m['max_e_window']


@pytest.mark.parametrize('scenario', [1, 2])
def test_default_formation_is_tight_at_the_end(default_runs, scenario):
    """The rms ||e|| over the last 20 s is <= 0.02 m in Scenarios 1 and 2."""
    assert np.all(default_runs[scenario]['rms_e_last'] <= 0.02)


@pytest.mark.parametrize('scenario', [1, 2, 3])
def test_default_commands_stay_under_the_limit(default_runs, scenario):
    """Commanded |u| <= 24 V after the first second; applied |u| <= 24 V always."""
    m = default_runs[scenario]
    assert np.all(m['max_abs_u_commanded_late'] <= 24.0)
    assert np.all(m['max_abs_u_applied'] <= 24.0)


def _rigid(pose, ref, angle, shift):
    """Move poses (N, 3) and a reference (z_d, z_d_dot, z_d_ddot) by a rigid motion."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s], [s, c]])
    moved = pose.copy()
    moved[:, :2] = pose[:, :2] @ R.T + shift
    moved[:, 2] = pose[:, 2] + angle
    return moved, (ref[0] @ R.T + shift, ref[1] @ R.T, ref[2] @ R.T)


@pytest.mark.parametrize('mode, invariant', [('body_velocity', True), ('paper', False)])
def test_body_input_makes_the_law_invariant_to_where_the_team_is(mode, invariant):
    """
    The body input makes the voltages independent of where the team is.

    With ``body_velocity`` the wheel voltages do not change when the whole scene is
    translated; with the printed input they do, once the network has learnt something.
    (Law (33) itself is not rotation-invariant: ``Tanh(e)`` saturates per world axis.)
    """
    sc = Scenario.load(1, 'default', overrides={'rbf.input': mode})
    view = sc.follower_params(sc.robots[0])
    rho, theta = sc.formation()
    rng = np.random.default_rng(5)
    a = build_controller(view, rho, theta, 'proposed')
    b = build_controller(view, rho, theta, 'proposed')
    pose = sc.initial_poses() + rng.normal(scale=0.3, size=(4, 3))
    differences = []
    for k in range(200):
        pose = pose + rng.normal(scale=0.01, size=pose.shape)
        t = 0.02 * k
        ref = (np.array([np.cos(0.1 * t), np.sin(0.1 * t)]),
               0.1 * np.array([-np.sin(0.1 * t), np.cos(0.1 * t)]),
               0.01 * np.array([-np.cos(0.1 * t), -np.sin(0.1 * t)]))
        moved, moved_ref = _rigid(pose, ref, 0.0, np.array([40.0, -25.0]))
        ua = a.step(pose, *ref, 0.02 if k else 0.0).u
        ub = b.step(moved, *moved_ref, 0.02 if k else 0.0).u
        differences.append(np.abs(ua - ub).max())
    if invariant:
        assert max(differences) < 1e-6
    else:
        assert max(differences) > 1e-3
