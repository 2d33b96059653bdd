"""Tests of the performance indices (62)-(63) and the run metrics."""

import math

import numpy as np
import pytest

from wmr_formation_ros.core.metrics import compute_metrics
from wmr_formation_ros.core.metrics import METRIC_KEYS
from wmr_formation_ros.core.metrics import rms
from wmr_formation_ros.core.metrics import settling_time


def test_settling_time_semantics():
    """Settling is the first sample after the last one at or above 0.1 m; None if never."""
    t = np.arange(6) * 0.5
    assert settling_time(t, np.array([0.5, 0.05, 0.2, 0.05, 0.01, 0.0])) == 1.5
    assert settling_time(t, np.array([0.5, 0.4, 0.3, 0.2, 0.11, 0.09])) == 2.5
    assert settling_time(t, np.full(6, 0.01)) == 0.0  # below from the start
    assert settling_time(t, np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.3])) is None  # above at end
    assert settling_time(t, np.full(6, 5.0)) is None
    # exactly at the threshold counts as not settled
    assert settling_time(t, np.array([0.0, 0.0, 0.1, 0.0, 0.0, 0.0])) == 1.5
    assert settling_time(t, np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0]), threshold=0.5) == 0.0


def test_rms_is_eq_62():
    """``sqrt(mean(x^2))`` over samples."""
    assert rms(np.array([3.0, -4.0])) == pytest.approx(math.sqrt(12.5))
    np.testing.assert_allclose(rms(np.array([[1.0, 2.0], [-1.0, 2.0]])), [1.0, 2.0])


def _series(K=50, N=2, seed=0):
    """Return a synthetic time-series dict with the keys the simulator records."""
    rng = np.random.default_rng(seed)
    t = np.arange(K) * 0.02
    decay = np.exp(-t / 0.2)[:, None, None]
    return {
        't': t,
        'e': rng.normal(size=(K, N, 2)) * decay,
        'u': np.clip(rng.normal(scale=20, size=(K, N, 2)), -24, 24),
        'u_commanded': rng.normal(scale=30, size=(K, N, 2)),
        'z_dot_hat': rng.normal(size=(K, N, 2)),
        'z_dot': rng.normal(size=(K, N, 2)),
        'w_norm': np.abs(rng.normal(size=(K, N, 2))),
        'alpha_m': np.abs(rng.normal(size=(K, N, 2))),
    }


def test_compute_metrics_schema_and_values():
    """Every follower gets every metric, computed from the series; ``mean`` averages them."""
    series = _series()
    metrics = compute_metrics(series, ['a', 'b'])
    assert set(metrics) >= {'followers', 'mean', 'duration_s', 'samples'}
    assert metrics['samples'] == 50
    assert metrics['duration_s'] == pytest.approx(1.0)
    assert [f['name'] for f in metrics['followers']] == ['a', 'b']
    for i, f in enumerate(metrics['followers']):
        assert set(f) == {'name', *METRIC_KEYS}
        assert f['rms_e1'] == pytest.approx(np.sqrt(np.mean(series['e'][:, i, 0] ** 2)))
        assert f['rms_e2'] == pytest.approx(np.sqrt(np.mean(series['e'][:, i, 1] ** 2)))
        assert f['rms_u1'] == pytest.approx(np.sqrt(np.mean(series['u'][:, i, 0] ** 2)))
        assert f['rms_u2'] == pytest.approx(np.sqrt(np.mean(series['u'][:, i, 1] ** 2)))
        assert f['max_abs_u_applied'] == pytest.approx(np.abs(series['u'][:, i]).max())
        assert f['max_abs_u_commanded'] == pytest.approx(np.abs(series['u_commanded'][:, i]).max())
        expected = settling_time(series['t'], np.linalg.norm(series['e'][:, i], axis=1))
        assert f['settling_time_s'] == expected
        assert f['final_alpha_m2'] == series['alpha_m'][-1, i, 1]
        assert all(isinstance(f[k], float) for k in METRIC_KEYS if f[k] is not None)
    for key in METRIC_KEYS:
        values = [f[key] for f in metrics['followers']]
        if any(v is None for v in values):
            assert metrics['mean'][key] is None
        else:
            assert metrics['mean'][key] == pytest.approx(np.mean(values))


def test_compute_metrics_non_finite_and_unsettled():
    """Non-finite metrics become None (JSON-safe); an unsettled follower makes the mean None."""
    series = _series()
    series['u_commanded'][3, 0, 0] = np.inf
    series['e'][-1, 1] = [1.0, 1.0]
    metrics = compute_metrics(series, ['a', 'b'])
    assert metrics['followers'][0]['max_abs_u_commanded'] is None
    assert metrics['followers'][1]['settling_time_s'] is None
    assert metrics['mean']['settling_time_s'] is None
    assert metrics['mean']['max_abs_u_commanded'] is None
