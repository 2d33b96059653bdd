"""Smooth runtime formation changes (core.formation_schedule)."""

import numpy as np
import pytest

from wmr_formation_ros.core.formation_schedule import (evaluate, FormationSchedule, peak_rates,
                                                       quintic, sample_formation,
                                                       ScheduledChanges)


def test_quintic_meets_its_boundary_conditions():
    c = quintic([1.0, 0.2], [0.3, -0.1], [0.5, 0.05], [2.0, -0.4], 2.5)
    q, dq, ddq = evaluate(c, 0.0)
    np.testing.assert_allclose(q, [1.0, 0.2])
    np.testing.assert_allclose(dq, [0.3, -0.1])
    np.testing.assert_allclose(ddq, [0.5, 0.05])
    q, dq, ddq = evaluate(c, 2.5)
    np.testing.assert_allclose(q, [2.0, -0.4])
    np.testing.assert_allclose([dq, ddq], 0.0, atol=1e-12)


def test_rest_to_rest_change_is_monotonic_and_bounded():
    sched = FormationSchedule(1.5, -0.5)
    t0, T = 100.0, 3.0
    sched.apply(sched.plan(3.0, 0.5, t0, T), 3.0, 0.5, t0, T)
    ts = np.linspace(t0 - 1.0, t0 + T + 1.0, 2001)
    qs, rates = zip(*(sched.sample(t) for t in ts))
    qs, rates = np.array(qs), np.array(rates)
    assert np.all(np.diff(qs, axis=0) >= -1e-12)
    v_max, a_max = peak_rates([1.5, 1.0], T)
    assert np.all(np.abs(rates[:, :2]).max(axis=0) <= v_max * (1 + 1e-6))
    assert np.all(np.abs(rates[:, 2:]).max(axis=0) <= a_max * (1 + 1e-3))
    np.testing.assert_allclose(np.abs(rates[:, :2]).max(axis=0), v_max, rtol=1e-3)
    # velocity is the derivative of the position (numerically)
    dt = ts[1] - ts[0]
    np.testing.assert_allclose(np.gradient(qs[:, 0], dt)[5:-5], rates[5:-5, 0], atol=2e-3)
    np.testing.assert_array_equal(qs[-1], [3.0, 0.5])
    np.testing.assert_array_equal(rates[-1], 0.0)   # exactly at rest afterwards
    assert not sched.changing


def test_retarget_mid_transition_is_continuous():
    sched = FormationSchedule(1.0, 0.0)
    sched.apply(sched.plan(2.0, 0.4, 0.0, 2.0), 2.0, 0.4, 0.0, 2.0)
    before = sched.sample(0.8)
    sched.apply(sched.plan(1.2, -0.2, 0.8, 2.0), 1.2, -0.2, 0.8, 2.0)
    after = sched.sample(0.8)
    np.testing.assert_allclose(before[0], after[0])
    np.testing.assert_allclose(before[1], after[1], atol=1e-12)
    np.testing.assert_allclose(sched.sample(10.0)[0], [1.2, -0.2])


def test_idle_schedule_gives_the_exact_values_and_zero_rates():
    sched = FormationSchedule(1.5, -0.7853981633974483)
    q, rates = sched.sample(12.0)
    assert q[0] == 1.5 and q[1] == -0.7853981633974483
    assert not rates.any()


def test_non_positive_duration_is_refused():
    with pytest.raises(ValueError, match='transition_time'):
        FormationSchedule(1.0, 0.0).plan(2.0, 0.0, 0.0, 0.0)


def test_sampled_formation_equals_stepping_the_schedule():
    """The vectorized samples equal apply_due + sample at every time (what a node does)."""
    changes = ScheduledChanges([1.0, 2.5, 10.0], [1.5, 2.0, 1.0], [0.5, -0.5, 0.2], 3.0)
    t = np.arange(800) * 0.02
    rows = sample_formation(1.5, -0.7, changes, t)
    schedule = FormationSchedule(1.5, -0.7)
    for k, tk in enumerate(t):
        changes.apply_due(schedule, tk)
        q, rates = schedule.sample(tk)
        np.testing.assert_array_equal(rows[k], np.concatenate([q, rates]))
    assert rows[0, 1] == -0.7 and np.all(rows[:50, 2:] == 0.0)   # nothing before 1 s
    np.testing.assert_array_equal(rows[-1], [1.0, 0.2, 0.0, 0.0, 0.0, 0.0])


def test_a_change_starts_at_its_own_time_whatever_the_samples():
    """A change at 1.01 s sampled every 20 ms starts at 1.01 s, not at the next sample."""
    changes = ScheduledChanges([1.01], [2.0], [0.3], 2.0)
    rows = sample_formation(1.5, 0.0, changes, np.array([1.02, 2.0, 3.0, 3.02]))
    schedule = FormationSchedule(1.5, 0.0)
    schedule.apply(schedule.plan(2.0, 0.3, 1.01, 2.0), 2.0, 0.3, 1.01, 2.0)
    for row, t in zip(rows, (1.02, 2.0, 3.0, 3.02)):
        q, rates = schedule.sample(t)
        np.testing.assert_allclose(row, np.concatenate([q, rates]), atol=1e-15)
    np.testing.assert_array_equal(rows[-1], [2.0, 0.3, 0, 0, 0, 0])


@pytest.mark.parametrize('times, rho, theta, name', [
    ([1.0, 0.5], [1.5, 1.5], [0.1, 0.2], 'formation.changes.time'),
    ([1.0], [1.5, 2.0], [0.1], 'formation.changes.rho'),
    ([1.0], [-1.5], [0.1], 'formation.rho'),
    ([1.0], [1.5], [2.0], 'formation.theta'),
])
def test_bad_changes_are_refused_naming_the_parameter(times, rho, theta, name):
    with pytest.raises(ValueError, match=name):
        ScheduledChanges(times, rho, theta, 3.0)


def test_no_changes_from_a_view_without_them():
    assert len(ScheduledChanges.from_params({'formation.rho': 1.0})) == 0
    view = {'formation.changes.time': [2.0], 'formation.changes.rho': [1.0],
            'formation.changes.theta': [0.1], 'formation.transition_time': 4.0}
    changes = ScheduledChanges.from_params(view)
    assert len(changes) == 1 and changes.duration == 4.0
