"""
A robot whose own fit stopped in a local minimum is refitted from the pooled estimate.

Measured on a 45 s lab excitation run (docs/lab_workflow.md): one of four identical
robots ended at b = 0.44 m, K1 0.21 N m/V with a heading residual of 35.8 mrad while the
pooled fit of all four sat at the 3 mrad noise.  Here a fit started far off and cut
short plays that robot; the pooled fit is the fit of the same record from the lab file.
"""

import argparse

import numpy as np
import pytest
from test_identify_lockstep import _lost, _run, _write_lockstep_bag, LAB
from wmr_formation_ros.core import identification as ident
from wmr_formation_ros.core.config import load_parameter_files, node_parameters, scenario_files
from wmr_formation_ros.core.simulation import follower_node
from wmr_formation_ros.records.bag import read_tracks
from wmr_formation_ros.tools import sysid

# long offline fits (15-40 s each): not in `make test-fast` (issue #20)
pytestmark = pytest.mark.slow

ARGS = argparse.Namespace(unexcited_rel_std=ident.UNEXCITED_REL_STD, scale='mass', fix=[],
                          disturbance='zero')


def test_a_fit_far_above_the_pooled_residual_is_refitted_from_the_pool(tmp_path):
    rows = _run()
    bag = tmp_path / 'bag'
    _write_lockstep_bag(bag, rows, _lost(len(rows)))
    raw = read_tracks([bag])
    robot = raw['robots'][0]
    segments = ident.make_segments(sysid.make_tracks(raw, True)[robot], 1.0)
    view = node_parameters(load_parameter_files(scenario_files(LAB)), follower_node(robot))
    params, options, limit = sysid.model_of(view)
    model = ident.Model.from_parameters(params, options, limit, 'paper')
    pooled = ident.identify(segments, model, sigma=sysid._sigma(view))
    theta = model.theta.copy()
    theta[ident.ESTIMATED.index('b')] *= 2.7
    theta[ident.ESTIMATED.index('K1')] *= 0.3
    stuck = ident.identify(segments, model.with_theta(theta), sigma=sysid._sigma(view),
                           max_nfev=2)
    assert stuck.rms_heading > sysid.REFIT_RATIO * pooled.rms_heading
    refit = sysid._refit_from_pool(stuck, pooled, view, ARGS)
    assert refit is not None
    assert refit.rms_heading < 1.2 * pooled.rms_heading
    b = ident.ESTIMATED.index('b')
    assert abs(refit.estimate[b] / pooled.estimate[b] - 1.0) < 0.02
    assert refit.extra['first_fit']['rms_heading_rad'] == stuck.rms_heading
    # a fit at the pooled residual is kept as it is
    assert sysid._refit_from_pool(pooled, pooled, view, ARGS) is None
    assert np.isfinite(refit.rms_position)
