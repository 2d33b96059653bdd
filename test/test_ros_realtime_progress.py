"""
The progress display advances with the leader's time in real time (issue #20 item 4).

Lockstep is covered by ``test_ros_lockstep`` (simulated time).  Here a real-time leader
runs alone (``autostart``, no team to wait for) and the bringup's
:class:`~wmr_formation_ros.bringup.monitor.Monitor`, what ``wmr-formation run`` shows
under its bar, reads its ``/diagnostics``: the time it reports must rise with the
leader's own clock, read from the leader's log lines, not from this machine's timing.
"""

import time

from conftest import release_domain
import pytest
from ros_test_utils import log_lines, params_files, start_node, stop_nodes

from wmr_formation_ros.bringup.monitor import Monitor

pytestmark = [pytest.mark.ros, pytest.mark.realtime]


@pytest.mark.timeout(90)
def test_the_progress_advances_with_the_real_time_leader(ros_env, tmp_path):
    monitor = Monitor(int(ros_env['ROS_DOMAIN_ID']), ['follower_1'], simulator=False,
                      states=False)
    leader = start_node('virtual_leader', [*params_files(1), '-p', 'autostart:=true',
                                           '-p', 'wait_for_team:=false'],
                        ros_env, tmp_path)
    seen = []   # (wall s, leader time s the display shows)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not seen or seen[-1][1] < 6.0):
            status = monitor.status()
            if status is not None and (not seen or status[0] != seen[-1][1]):
                seen.append((time.time(), status[0]))
            time.sleep(0.05)
    finally:
        monitor.close()
        stop_nodes([leader])
        release_domain(ros_env['ROS_DOMAIN_ID'])
    times = [t for _, t in seen]
    assert len(times) >= 3 and times[-1] >= 6.0, f'the display showed {seen}'
    assert times == sorted(times), times                # it never goes back
    assert len(set(times)) == len(times)                # and it moves at each report
    # the leader's clock, from its own log: with autostart its time 0 is taken just before
    # it logs 'leader ..., running=True', so a report received at wall time w shows at
    # most w - (that line's stamp): the leader's time is real time, not a step count
    log = leader.log_path.read_text()
    started = log_lines(log, ('leader figure_eight', 'leader open_loop'))
    assert started, log
    for wall, shown in seen:
        assert 0.0 <= shown <= wall - started[0][0] + 0.05, (wall - started[0][0], shown)
