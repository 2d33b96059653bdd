"""
Issue #21 item 3: a large lockstep team completes, stops cleanly, and a stall ends the run.

32 followers (``config/team_32_figure_eight.yaml``) over the whole ``wmr-formation run``:
one process per follower put 35 DDS participants on this computer, and the two that got
participant ids 32 and 33 never found the leader (34): rmw_fastrtps' localhost discovery
announces to 32 participant ports only.  The default layout (one ``follower_team``
process per core) keeps the team at a few participants.  A follower that cannot answer
(its reference remapped away from the leader) ends the run after ``lockstep_give_up``
with one line naming it and what it lacks.
"""

import os
import re
import subprocess
import sys

from conftest import release_domain
import numpy as np
import pytest
from ros_test_utils import CONFIG, ROOT
from wmr_formation_ros.core.simulation import Scenario, simulate
from wmr_formation_ros.records.results import load_series
import yaml

CLI = [sys.executable, '-m', 'wmr_formation_ros.cli']
TEAM_32 = CONFIG / 'team_32_figure_eight.yaml'
DURATION = 4.0   # s simulated (~20 s stepping + ~15 s start-up and figures on 2 cores)


def _run(args, env, timeout):
    out = subprocess.run(CLI + ['run', *args, '--no-progress', '--domain-id',
                                env['ROS_DOMAIN_ID']], env=env, cwd=ROOT,
                         capture_output=True, text=True, timeout=timeout)
    return out, out.stdout + out.stderr


@pytest.mark.ros
@pytest.mark.timeout(180)
@pytest.mark.parametrize('transport', ['per-robot', 'team'])
def test_32_followers_in_lockstep_complete_equal_offline_and_stop_without_force(
        ros_env, tmp_path, transport):
    env = dict(ros_env)
    try:
        out, text = _run([str(TEAM_32), '--lockstep', '--duration', str(DURATION),
                          '--transport', transport, '--output', str(tmp_path / 'run')],
                         env, 170)
    finally:
        release_domain(env['ROS_DOMAIN_ID'])
    assert out.returncode == 0, text[-3000:]
    assert 'stopping the team needed' not in text, text[-3000:]   # no SIGTERM, no SIGKILL
    log = (tmp_path / 'run' / 'logs' / 'plant_simulator.log').read_text()
    assert 'no voltages from' not in log, log[-3000:]             # every step answered
    # the default layout: one follower_team process per core
    teams = sorted(p.name for p in (tmp_path / 'run' / 'logs').glob('follower_team_*.log'))
    assert teams == [f'follower_team_{k + 1}.log' for k in range(min(32, os.cpu_count()))]
    team_log = (tmp_path / 'run' / 'logs' / teams[0]).read_text()
    assert ('team transport for' in team_log) == (transport == 'team'), team_log[-3000:]
    series = load_series(tmp_path / 'run')
    offline = simulate(Scenario.load(TEAM_32), 'proposed', duration=DURATION)
    assert series['pose'].shape == offline.series['pose'].shape == (200, 32, 3)
    np.testing.assert_allclose(series['pose'], offline.series['pose'], atol=1e-6)
    np.testing.assert_allclose(series['u'], offline.series['u'], atol=1e-6)


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_a_follower_without_the_leader_ends_the_run_with_one_line_naming_it(
        ros_env, tmp_path):
    env = dict(ros_env)
    quick = tmp_path / 'give_up.yaml'
    quick.write_text(yaml.safe_dump({'/plant_simulator': {'ros__parameters': {
        'lockstep_timeout': 1.0, 'lockstep_give_up': 4.0}}}))
    try:
        out, text = _run(['1', '--lockstep', '--duration', '20', '--output',
                          str(tmp_path / 'run'), '--params-file', str(quick),
                          '--remap', 'follower_2:/leader/reference:=/nowhere/reference'],
                         env, 110)
    finally:
        release_domain(env['ROS_DOMAIN_ID'])
    assert out.returncode == 1, text[-3000:]
    lines = [x for x in out.stdout.splitlines() if 'lockstep stalled' in x]
    assert len(lines) == 1, out.stdout[-3000:]
    line = lines[0]
    assert re.match(r'lockstep stalled at step \d+ \(t = [\d.]+ s\) within', line), line
    assert 'lockstep_give_up = 4 s' in line and '1 of 4 followers silent' in line, line
    assert 'follower_2: no reference' in line and 'leader was never discovered' in line, line
    assert 'follower_1' not in line and 'Traceback' not in text, text[-3000:]
    assert 'stopping the team needed' not in text, text[-3000:]
    log = (tmp_path / 'run' / 'logs' / 'plant_simulator.log').read_text()
    assert log.count('lockstep stalled') == 1, log[-3000:]
