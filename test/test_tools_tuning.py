"""
``wmr-formation tune`` and ``wmr-formation robustness`` on small problems.

Each test runs the real tools (CMA-ES, the batched kernel, Dask) on budgets that
fit in seconds.
"""

import json

import numpy as np
import pytest
from wmr_formation_ros.core.config import load_parameter_files, WILDCARD
from wmr_formation_ros.core.simulation import Scenario, simulate
from wmr_formation_ros.tools import robustness
from wmr_formation_ros.tools import tuning
import yaml

SMALL_SPACE = {
    'controller': 'proposed',
    'variant': 'corrected',
    'fixed': {'rbf.input': 'body_velocity'},
    'parameters': {
        # a deliberately sluggish start: small k_p and lambda_p
        'proposed.k_p': {'low': 2.0, 'high': 30.0, 'log': True, 'init': 2.2},
        'proposed.lambda_p': {'low': 0.6, 'high': 4.0, 'log': True, 'init': 0.65},
    },
    'evaluation': {'scenarios': [2], 'duration': 8.0, 'transient': {2: 3.0},
                   'last_window': 3.0, 'plants': {'count': 0}, 'delay_steps': [0]},
}


@pytest.fixture
def small_space(tmp_path):
    path = tmp_path / 'space.yaml'
    path.write_text(yaml.safe_dump(SMALL_SPACE))
    return path


def test_tuner_improves_the_objective_within_a_tiny_budget(small_space, tmp_path):
    """3 generations x 4 candidates beat the start; the tuned file is a loadable parameter file."""
    space = tuning.Space.load(small_space)
    out = tmp_path / 'tune'
    best = tuning.tune(space, out, generations=3, popsize=4, seed=2, progress=False,
                       figures=False)
    history = json.loads((out / 'history.json').read_text())
    assert best['objective'] < 0.8 * history['initial']['objective']
    assert len(history['generations']) == 3
    # the tuned file is an ordinary ROS 2 parameter file with the best values
    merged = load_parameter_files([out / 'tuned.yaml'])[WILDCARD]
    assert merged['rbf.input'] == 'body_velocity'
    np.testing.assert_allclose(merged['proposed.k_p'], best['overrides']['proposed.k_p'])
    # ... that the offline simulator accepts unchanged
    result = simulate(Scenario.load(2, 'corrected', extra=[out / 'tuned.yaml']), 'proposed',
                      duration=1.0)
    assert result.metrics['mean']['rms_e1'] is not None
    assert (out / 'report.md').read_text().startswith('# Tuning report')


def test_tuner_resumes_where_it_stopped(small_space, tmp_path):
    """A resumed run continues the same search (same history as one uninterrupted run)."""
    space = tuning.Space.load(small_space)
    a, b = tmp_path / 'a', tmp_path / 'b'
    tuning.tune(space, a, generations=2, popsize=4, seed=3, progress=False, figures=False)
    tuning.tune(tuning.Space.load(small_space), b, generations=1, popsize=4, seed=3,
                progress=False, figures=False)
    tuning.tune(tuning.Space.load(small_space), b, generations=2, popsize=4, seed=3,
                resume=True, progress=False, figures=False)
    ha = json.loads((a / 'history.json').read_text())
    hb = json.loads((b / 'history.json').read_text())
    objs = [[r['objective'] for r in g['candidates']] for g in ha['generations']]
    assert objs == [[r['objective'] for r in g['candidates']] for g in hb['generations']]


def test_condition_55_violations_are_refused_without_simulation(small_space):
    """A candidate with k_p - 1 <= lambda_p is infeasible, ranked by its violation."""
    space = tuning.Space.load(small_space)
    ev = tuning.Evaluator(space)
    lo = ev.evaluate([np.array([0.0, 1.0])])[0]      # k_p = 2, lambda_p = 4: (55) fails
    assert not lo['feasible'] and 'lambda_min(k_p - I)' in lo['reason']
    assert lo['objective'] >= tuning.INFEASIBLE


def test_space_file_errors_name_the_key(tmp_path):
    """A misspelt section or a dimension without bounds is refused with its name."""
    bad = dict(SMALL_SPACE, paramters={})
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(bad))
    with pytest.raises(ValueError, match='paramters'):
        tuning.Space.load(path)
    bad = dict(SMALL_SPACE, parameters={'proposed.k_p': {'low': 1.0}})
    path.write_text(yaml.safe_dump(bad))
    with pytest.raises(ValueError, match='proposed.k_p'):
        tuning.Space.load(path)


DISTRIBUTION = {
    'runs': 6, 'seed': 11, 'scenario': 1, 'controller': 'proposed', 'variant': 'default',
    'duration': 4.0, 'chunk': 4, 'windows': {'transient': 1.0, 'last_window': 2.0},
    'plant': {'m_c': 0.3, 'I_c': 0.3, 'friction': 0.5, 'K_tau': 0.1},
    'initial_pose': {'position': 0.2, 'heading': 0.1},
    'noise_scale': {'low': 0.5, 'high': 2.0}, 'delay_steps': [0, 1],
    'drop_probability': {'low': 0.0, 'high': 0.1},
}


@pytest.fixture
def distribution(tmp_path):
    path = tmp_path / 'dist.yaml'
    path.write_text(yaml.safe_dump(DISTRIBUTION))
    return robustness.load_distribution(path)


def test_robustness_run_is_reproduced_from_its_seed(distribution, tmp_path):
    """Run 4 alone equals run 4 of the study (other chunking, other batch)."""
    rows = robustness.run_study(distribution, progress=False)
    assert [r['run'] for r in rows] == list(range(6))
    again = robustness.run_chunk(distribution, [4])[0]
    assert again == rows[4]
    assert len({r['factor_m_c'] for r in rows}) == 6      # every run its own plant
    summary = robustness.write_outputs(distribution, rows, tmp_path / 'mc', 1.0,
                                       figures=True)
    assert summary['runs'] == 6 and (tmp_path / 'mc' / 'cdf.png').exists()
    assert 'p95' in summary['rms_e_last']


def test_dask_cluster_gives_the_local_result(distribution):
    """The same study on a Dask local cluster equals the local run, row for row."""
    from dask.distributed import LocalCluster
    local = robustness.run_study(distribution, progress=False)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster:
        remote = robustness.run_study(distribution, scheduler=cluster.scheduler_address,
                                      progress=False)
    assert remote == local


def test_distribution_file_with_unknown_key_is_refused(tmp_path):
    """A misspelt key (``plants`` for ``plant``) is an error naming it."""
    path = tmp_path / 'dist.yaml'
    path.write_text(yaml.safe_dump(dict(DISTRIBUTION, plants={})))
    with pytest.raises(ValueError, match='plants'):
        robustness.load_distribution(path)
