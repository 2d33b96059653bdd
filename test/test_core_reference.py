"""Holding and extrapolating the leader reference: one rule, and the core hooks it uses."""

import numpy as np
import pytest

from wmr_formation_ros.core.controllers import build_controller
from wmr_formation_ros.core.leader import Reference
from wmr_formation_ros.core.reference import held_references, hold_index, ReferenceBuffer
from wmr_formation_ros.core.simulation import Scenario
from wmr_formation_ros.core.timing import to_s

MS = 1_000_000


def references(stamps, seed=0):
    rng = np.random.default_rng(seed)
    return [Reference(to_s(s), *rng.normal(size=(3, 3))) for s in stamps]


def test_held_references_equal_extrapolating_each_reference_bitwise():
    stamps = np.array([1_700_000_000_000 * MS + k * 20 * MS for k in range(5)])
    refs = references(stamps)
    query = np.array([stamps[0] - MS, stamps[0], stamps[1] + 7 * MS, stamps[4] + 33 * MS])
    out = held_references(stamps, [r.p for r in refs], [r.p_dot for r in refs],
                          [r.p_ddot for r in refs], query)
    assert np.isnan(out[:, 0]).all()                      # before the first reference
    for k, i in ((1, 0), (2, 1), (3, 4)):
        want = refs[i] if stamps[i] == query[k] else refs[i].extrapolate(to_s(query[k]))
        for j, name in enumerate(('p', 'p_dot', 'p_ddot')):
            np.testing.assert_array_equal(out[j, k], getattr(want, name))
    np.testing.assert_array_equal(out[0, 1], refs[0].p)   # exact stamp: as received
    np.testing.assert_array_equal(hold_index(stamps, query), [-1, 0, 1, 4])


def test_buffer_holds_increasing_stamps_and_falls_back_to_the_oldest():
    buf = ReferenceBuffer(maxlen=3)
    with pytest.raises(LookupError):
        buf.at(0)
    refs = references([10 * MS, 20 * MS, 30 * MS, 40 * MS])
    for stamp, ref in zip((10, 20, 30, 40), refs):
        assert buf.add(stamp * MS, ref) is None
    assert 'not after' in buf.add(35 * MS, refs[0])
    assert len(buf) == 3 and buf.newest_stamp == 40 * MS
    assert buf.at(30 * MS) is refs[2]
    np.testing.assert_array_equal(buf.at(25 * MS).p, refs[1].extrapolate(to_s(25 * MS)).p)
    np.testing.assert_array_equal(buf.at(5 * MS).p, refs[1].extrapolate(to_s(5 * MS)).p)
    assert buf.covers(40 * MS) and not buf.covers(41 * MS)


def test_controller_formation_setter_and_observer_restart():
    params = Scenario.load(1).follower_params('follower_1')
    c = build_controller(params, [1.0], [0.5])
    c.set_formation(1.5, 0.25, np.array([0.1, 0.0, 0.0, 0.0]))
    assert (c.rho[0], c.theta[0]) == (1.5, 0.25) and c.formation_moving
    c.set_formation(1.5, 0.25)
    assert c.formation_moving   # rates unchanged when not given
    obs = c.observer
    obs.pi2[:] = 3.0
    obs.reinitialize(np.array([[1.0, 2.0]]))
    np.testing.assert_array_equal(obs.pi1, [[1.0, 2.0]])
    np.testing.assert_array_equal(obs.pi2, 0.0)
    assert obs.initialized.all()
