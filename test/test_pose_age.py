"""Pose-age statistics of the follower diagnostics (supervision/pose_age.py), without DDS."""

from wmr_formation_ros.supervision.pose_age import PoseAges

MS = 1_000_000


def test_median_and_max_over_the_last_second():
    ages = PoseAges()
    for k in range(100):   # 50 Hz for 2 s, latency 2 ms, one late pose
        now = 10_000 * MS + k * 20 * MS
        ages.add(now, now - (30 * MS if k == 90 else 2 * MS))
    p50, worst = ages.summary(10_000 * MS + 99 * 20 * MS)
    assert p50 == 2 * MS and worst == 30 * MS
    assert ages.summary(10_000 * MS + 99 * 20 * MS + 2000 * MS) is None   # all too old


def test_clock_offsets_in_both_directions_warn():
    for offset in (+50 * MS, -50 * MS):   # stamps 50 ms ahead of / behind the node clock
        ages = PoseAges()
        for k in range(50):
            now = 5_000 * MS + k * 20 * MS
            ages.add(now, now + offset - 1 * MS)
        now = 5_000 * MS + 49 * 20 * MS
        p50 = ages.summary(now)[0]
        assert abs(p50 - (1 * MS - offset)) <= 1
        text = ages.warning(now, 30 * MS)
        assert 'max_pose_age 30 ms' in text
        assert ('behind' if offset < 0 else 'ahead of') in text
        assert ages.warning(now, 60 * MS) is None
