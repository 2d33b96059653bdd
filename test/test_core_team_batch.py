"""
Formation changes offline and teams that hear each other in the batch (issue #22).

Scheduled changes (``formation.changes.*``) are precomputed per step from the same
:class:`ScheduledChanges` the follower node uses; a team whose followers filter
(``safety.enabled``) runs in the coupled kernel (``kernel.run_team``), and a team
without the filter gives the same run there as in the uncoupled kernel, bit for bit.
"""

import numpy as np
import pytest

from wmr_formation_ros.core import batch, kernel
from wmr_formation_ros.core.formation_schedule import sample_formation, ScheduledChanges
from wmr_formation_ros.core.simulation import Scenario, simulate
from wmr_formation_ros.records.plotting import pair_distance

pytestmark = pytest.mark.skipif(not kernel.COMPILED, reason='numba not installed')
SWAP = 'safety_swap'


def _swap(enabled, **extra):
    return Scenario.load(SWAP, 'default', overrides=dict({'safety.enabled': enabled}, **extra))


def test_coupled_kernel_without_filter_equals_the_uncoupled_kernel():
    """distances=True runs run_team: without the filter every series is bit for bit the same."""
    sc = Scenario.load(1, 'default')
    members = [batch.Member.from_scenario(sc, 'proposed'),
               batch.Member.from_scenario(sc, 'comparison', delay_steps=1,
                                          drop_probability=0.05, seed=3)]
    a = batch.run(members, 3.0, record=True)
    b = batch.run(members, 3.0, record=True, distances=True)
    for key, value in a.series.items():
        np.testing.assert_array_equal(value, b.series[key], err_msg=key)
    np.testing.assert_array_equal(a.acc[:, :kernel.A_MIN_DIST], b.acc[:, :kernel.A_MIN_DIST])
    assert np.all(np.isnan(a.robot_metrics()['min_pair_distance']))
    # the nearest team-mate of every robot at every step, as the poses say
    for m in range(2):
        sl = b.robots(m)
        nearest = b.series['min_distance'][:, sl].min(axis=1)
        np.testing.assert_allclose(nearest, pair_distance(b.series['pose'][:, sl]), rtol=1e-14)
        assert b.robot_metrics()['min_pair_distance'][sl].min() == pytest.approx(nearest.min())
    assert np.all(b.series['safety_status'] == -1.0)


def test_scheduled_swap_is_the_formation_the_controller_and_the_error_use():
    """The swap's formation rows are the schedule's; the true error uses the moving slot."""
    sc = _swap(False)
    result = simulate(sc, 'proposed', duration=20.0)
    form = result.series['formation']
    t = result.series['t']
    view = sc.follower_params('follower_1')
    expected = sample_formation(view['formation.rho'], view['formation.theta'],
                                ScheduledChanges.from_params(view), t)
    np.testing.assert_array_equal(form[:, 0], expected)
    assert np.all(form[:, 1, 2:] == 0.0)                      # follower_2 keeps its slot
    np.testing.assert_allclose(form[-1, [0, 2], 1], [np.pi / 4, -np.pi / 4])
    # without the filter the swapped pair meets (slots coincide half-way): a collision
    assert result.metrics['team']['min_distance_m'] < 0.2
    e = np.linalg.norm(result.series['e'], axis=2)
    assert e[t > 18.0].max() < 0.05                            # and the new slots are reached


def test_filter_runs_in_the_batch_and_reports():
    """With safety.enabled the swap keeps min_distance: statuses, margins, metrics recorded."""
    sc = _swap(True)
    member = batch.Member.from_scenario(sc, 'proposed')
    res = batch.run([member], 25.0, record=True)
    met = res.robot_metrics()
    status = res.series['safety_status']
    assert set(np.unique(status[np.isfinite(status)])) <= {0.0, 1.0, 2.0, 3.0}
    assert np.all(met['safety_filtered_share'] >= 0.0) and np.any(met['safety_filtered_share'] > 0)
    assert np.all(np.isfinite(met['min_pair_distance']))
    limit = sc.follower_params('follower_1')['safety.min_distance']
    assert met['min_pair_distance'].min() >= limit     # without the filter: 0.004 m
    assert np.all(np.abs(res.series['u']) <= 24.0)
    finite = np.isfinite(res.series['safety_margin'])
    assert finite.any()
    np.testing.assert_array_equal(met['min_safety_margin'],
                                  np.nanmin(np.where(finite, res.series['safety_margin'],
                                                     np.inf), axis=0))


def test_a_filtered_member_leaves_the_others_of_its_batch_alone():
    """A batch of a filtered and an unfiltered team: the unfiltered one runs as alone."""
    plain = batch.Member.from_scenario(Scenario.load(1, 'default'), 'proposed')
    alone = batch.run([plain], 3.0, record=True)
    both = batch.run([batch.Member.from_scenario(_swap(True), 'proposed'), plain], 3.0,
                     record=True)
    sl = both.robots(1)
    for key in ('pose', 'u', 'u_commanded', 'w_norm'):
        np.testing.assert_array_equal(both.series[key][:, sl], alone.series[key], err_msg=key)


def test_recovery_time_counts_from_the_end_of_each_change():
    """max_recovery_s: from the start and from each change's end until ||e|| < 2 cm."""
    sc = _swap(False)
    result = batch.run([batch.Member.from_scenario(sc, 'proposed')], 25.0, record=True)
    met = result.robot_metrics()
    rec = result.series
    form = rec['formation']
    from wmr_formation_ros.core.series import derive
    e = np.linalg.norm(derive(rec['pose'], rec['v'], rec['leader'][:, 0, :3], form[..., 0],
                              form[..., 1])['e'], axis=2)
    steps = np.arange(len(e))
    for i in (0, 2):
        end = np.flatnonzero(np.any(form[:, i, 2:] != 0.0, axis=1)).max() + 1
        back = steps[(steps >= end) & (e[:, i] < kernel.RECOVERY_ERROR)][0]
        start = steps[e[:, i] < kernel.RECOVERY_ERROR][0]
        assert met['max_recovery_s'][i] == pytest.approx(max(back - end, start) * 0.02)
    assert met['max_recovery_s'][1] == pytest.approx(
        steps[e[:, 1] < kernel.RECOVERY_ERROR][0] * 0.02)


def test_study_draws_swaps_and_separated_starts_reproducibly():
    """robustness: slot swaps at random times, starts apart, the same from (seed, run) again."""
    from wmr_formation_ros.tools import robustness
    spec = robustness.load_distribution('robustness_safety')
    sc = robustness._scenario(spec)
    a, b = (robustness.sample_run(spec, sc, 7) for _ in range(2))
    assert a == b and len(a['swaps']) == 2
    start = sc.initial_poses() + np.array(a['pose_offsets'])
    d = np.linalg.norm(start[:, None, :2] - start[None, :, :2], axis=2)
    assert d[~np.eye(len(d), dtype=bool)].min() >= spec['initial_pose']['separation']
    t0, t1 = spec['formation_swaps']['window']
    assert all(t0 <= t <= t1 and i != j for t, i, j in a['swaps'])
    views = [dict(sc.follower_params(r)) for r in sc.robots]
    slots = [(v['formation.rho'], v['formation.theta']) for v in views]
    robustness._swap_changes(views, [(20.0, 0, 2), (30.0, 2, 1)], 3.0)
    assert views[0]['formation.changes.time'] == [20.0]
    assert (views[0]['formation.changes.rho'][0], views[0]['formation.changes.theta'][0]) \
        == slots[2]
    assert views[2]['formation.changes.time'] == [20.0, 30.0]
    assert (views[2]['formation.changes.rho'][1], views[2]['formation.changes.theta'][1]) \
        == slots[1]
    assert 'formation.changes.time' not in views[3]
    # an old distribution (no swaps, no separation) keeps its draws
    old = robustness.load_distribution('robustness')
    assert set(robustness.sample_run(old, robustness._scenario(old), 3)) == {
        'factors', 'pose_offsets', 'noise_scale', 'delay_steps', 'drop_probability',
        'sensor_seed'}


def test_study_rows_report_collisions_and_recovery():
    """Two runs of the study with and without the filter: per-run team metrics are there."""
    from wmr_formation_ros.tools import robustness
    spec = robustness.load_distribution('robustness_safety')
    spec['duration'] = 4.0
    for enabled in (True, False):
        spec['safety'] = dict(spec['safety'], enabled=enabled)
        rows = robustness.run_chunk(spec, [0, 1])
        for row in rows:
            assert row['collided'] == (row['min_pair_distance'] < 0.4)
            assert row['recovered'] == (row['max_recovery_s'] <= spec['recovery_time'])
            assert (row['safety_filtered_share'] > 0.0) == enabled or not enabled
        summary = robustness.summarize(rows)
        assert summary['collided'] == sum(r['collided'] for r in rows)
