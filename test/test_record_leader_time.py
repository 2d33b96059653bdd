"""The simulator's record keeps the leader's own time of each reference (issue #22)."""

import numpy as np

from wmr_formation_ros.core.leader import Reference
from wmr_formation_ros.interface.record import leader_times, Recorder

MS = 1_000_000


def _record(tmp_path, leader_ns):
    rec = Recorder(['follower_1'], 'realtime')
    ref = Reference(0.0, np.zeros(3), np.zeros(3), np.zeros(3))
    for k, lead in enumerate(leader_ns):   # references every 20 ms from 1 s of node time
        rec.add_reference(1000 * MS + 20 * MS * k, ref, lead)
    rec.add(0.0, 1000 * MS, np.zeros((1, 3)), np.zeros((1, 2)), np.zeros((1, 3)),
            np.zeros((1, 2)))
    path = tmp_path / 'record.npz'
    rec.save(path)
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def test_leader_time_of_each_step_from_the_newest_reference(tmp_path):
    # the leader holds (time 0) for two references, then runs
    record = _record(tmp_path, [0, 0, 0, 20 * MS, 40 * MS])
    stamps = np.array([990, 1000, 1030, 1065, 1090]) * MS
    times = leader_times(record, stamps)
    assert np.isnan(times[0])   # before the first reference
    np.testing.assert_allclose(times[1:], [0.0, 0.01, 0.025, 0.05])


def test_a_record_without_leader_times_gives_none(tmp_path):
    assert leader_times(_record(tmp_path, [None, None]), [1000 * MS]) is None
