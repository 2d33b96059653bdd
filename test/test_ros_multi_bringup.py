"""
Issue #14 §1: two bringups in one ROS domain (``--only`` halves) form one team.

Part A (``simulator,leader,recorder``) and part B (the two followers) run as
separate ``wmr-formation run`` processes on one domain, as two computers would;
A's results show that the team converged.  Real time on a 2-core machine:
generous bounds only.
"""

import json
import signal
import subprocess
import sys

from conftest import next_domain_id, release_domain
import numpy as np
import pytest
from ros_test_utils import initial_formation_errors, ROOT
from wmr_formation_ros.core.simulation import Scenario
from wmr_formation_ros.records.results import load_series
import yaml

# the real-time tier (issue #20): wall-clock DDS timing, `make test-realtime`
pytestmark = pytest.mark.realtime

CLI = [sys.executable, '-m', 'wmr_formation_ros.cli']
DURATION = 18.0   # s of wall time for the simulated half (the leader starts a few s late)
# test_ros_team.py: offline ||e|| < 0.055 m over the last 5 s; real time 0.3 m bound
ERROR_BOUND = 0.3
HARDWARE = 20.0   # s of wall time of the hardware bringup


def _two_robots(tmp_path):
    """Write a parameter file that cuts the team to follower_1 and follower_2."""
    path = tmp_path / 'two_robots.yaml'
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': {
        'robots': ['follower_1', 'follower_2']}}}))
    return path


def _beside(background, foreground, env, domain, timeout):
    """
    Run bringup ``foreground`` while bringup ``background`` runs, as two computers would.

    The background one (started first) is stopped with SIGINT once the foreground one
    ended, and killed if it does not stop; the domain is released.  Returns the
    foreground ``CompletedProcess``, the background ``Popen`` and its output.
    """
    back = subprocess.Popen(CLI + background, env=env, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        front = subprocess.run(CLI + foreground, env=env, cwd=ROOT, capture_output=True,
                               text=True, timeout=timeout)
        back.send_signal(signal.SIGINT)
        back_out, _ = back.communicate(timeout=30)
    finally:
        if back.poll() is None:
            back.kill()
            back.wait()
        release_domain(domain)
    return front, back, back_out


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(150)
def test_two_bringups_in_one_domain_form_one_team(tmp_path, ros_env):
    domain = next_domain_id()
    two = _two_robots(tmp_path)
    common = ['run', '1', '--params-file', str(two), '--realtime', '--domain-id', str(domain),
              '--no-progress']
    env = dict(ros_env, ROS_DOMAIN_ID=str(domain))
    base, robots, robots_out = _beside(
        common + ['--only', 'follower_1,follower_2', '--duration', '120',
                  '--output', str(tmp_path / 'robots')],
        common + ['--only', 'simulator,leader,recorder', '--duration', str(DURATION),
                  '--output', str(tmp_path / 'base')], env, domain, timeout=110)
    assert base.returncode == 0, base.stdout + base.stderr
    assert f'ROS_DOMAIN_ID={domain}' in base.stdout and 'part simulator,leader,recorder' \
        in base.stdout
    assert robots.returncode == 0, robots_out
    assert 'part follower_1,follower_2' in robots_out and 'no results here' in robots_out
    series = load_series(tmp_path / 'base')
    t, error = series['t'], np.linalg.norm(series['e'], axis=2)
    last = t >= t[-1] - 3.0
    assert t[-1] > DURATION - 2.0
    assert np.all(np.isfinite(error[last])) and error[last].max() < ERROR_BOUND, \
        error[last].max(axis=0)
    # it did have to converge: the record starts at the initial poses, far from the slots
    # (not the first row with a reference: the followers start first, in the other part,
    # and one was once at 0.28 m when the simulator's record got the leader's reference)
    scenario = Scenario.load(1, extra=[str(two)])
    assert series['pose'][0] == pytest.approx(scenario.initial_poses())
    assert initial_formation_errors(scenario, series['pose'][0]).min() > 1.0
    assert json.loads((tmp_path / 'base' / 'metrics.json').read_text())


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(150)
def test_a_hardware_bringup_arms_the_team_then_starts_the_leader(tmp_path, ros_env):
    """The lab path: ``--no-simulator`` against robots that a second bringup simulates."""
    domain = next_domain_id()
    two = _two_robots(tmp_path)
    common = ['run', '1', '--params-file', str(two), '--no-progress']
    # the caller's network: the hardware bringup keeps it, the simulated robots get it
    env = dict(ros_env, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    lab, _robots, _out = _beside(
        common + ['--realtime', '--only', 'simulator', '--domain-id', str(domain),
                  '--duration', '120', '--output', str(tmp_path / 'robots')],
        common + ['--no-simulator', '--start-leader', '--duration', str(HARDWARE),
                  '--output', str(tmp_path / 'lab')], env, domain, timeout=120)
    out = lab.stdout + lab.stderr
    assert lab.returncode == 0, out
    assert f'ROS_DOMAIN_ID={domain}' in out and "the caller's network" in out
    assert 'every follower armed; leader started' in out
    series = load_series(tmp_path / 'lab')
    error = np.linalg.norm(series['e'], axis=2)
    valid = np.all(np.isfinite(error), axis=1)
    assert valid.sum() > 100
    # armed, ramped and re-approached: the error shrinks, never a dash (bounded speed)
    first, last = error[valid][:25].mean(axis=0), error[valid][-25:].mean(axis=0)
    assert np.all(last < 0.5 * first) and np.all(last < 1.0), (first, last)
