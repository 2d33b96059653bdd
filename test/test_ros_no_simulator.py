"""``wmr-formation run --no-simulator`` against an external plant process (a lab's robots)."""

import json
from pathlib import Path
import signal
import subprocess
import sys

from conftest import make_ros_env, next_domain_id, release_domain
from external_plant import formation_error, leader_at
import numpy as np
import pytest

from wmr_formation_ros.core.simulation import Scenario
from wmr_formation_ros.interface.contract import REFERENCE
from wmr_formation_ros.records.bag import read_messages, read_series
import yaml

# the real-time tier (issue #20): wall-clock DDS timing, `make test-realtime`
pytestmark = pytest.mark.realtime

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, '-m', 'wmr_formation_ros.cli']
PLANT = [sys.executable, str(ROOT / 'test' / 'external_plant.py')]
RUN_S = 16.0   # s of wall clock the bringup runs once the leader is up
TRACKING_TOL = 0.05   # m on the rms error norm: two real-time runs differ by their jitter
# On robots the followers start disarmed and re-approach their slot after arming at
# reapproach_speed (issue #14): a lab that starts 3-4 m away raises it to keep the run short
# An arena makes it a lab file for the bringup: the team_guard runs too (issue #19),
# starts with the team stop latched and is released before the followers are armed
TWO_ROBOTS = {'/**': {'ros__parameters': {'robots': ['follower_1', 'follower_2'],
                                          'reapproach_speed': 3.0, 'arm_ramp_time': 0.5,
                                          'arena': {'x': [-40.0, 40.0], 'y': [-40.0, 40.0]},
                                          # the paper's robot (r = 0.25 m) re-approaches at
                                          # 3 m/s here: a pose 81 ms after the last one moved
                                          # 0.268 m, a "jump" for the default 2 m/s
                                          'guard': {'max_speed': 6.0}}}}


def two_robot_file(tmp_path):
    path = tmp_path / 'two_robots.yaml'
    path.write_text(yaml.safe_dump(TWO_ROBOTS))
    return path


def start_plant(env, out, *extra):
    """Start the external plant; its output goes to ``out.with_suffix('.log')``."""
    log = open(out.with_suffix('.log'), 'w')
    proc = subprocess.Popen(PLANT + ['--out', str(out), *extra], env=env, stdout=log,
                            stderr=subprocess.STDOUT, cwd=str(ROOT), start_new_session=True)
    proc.log = log
    return proc


def stop_plant(proc):
    """SIGINT the plant (it writes its record) and wait."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        code = proc.wait(20)
    except subprocess.TimeoutExpired:
        proc.kill()
        code = proc.wait()
    proc.log.close()
    return code


def run_team(tmp_path, *plant_args):
    """``run 1 --no-simulator`` (two robots) against the external plant; return the results."""
    domain = next_domain_id()
    env = make_ros_env(tmp_path / 'ros_log', domain)
    out, record = tmp_path / 'out', tmp_path / 'plant.npz'
    team = str(two_robot_file(tmp_path))
    plant = start_plant(env, record, '--params-file', team, *plant_args)
    try:
        run = subprocess.run(CLI + ['run', '1', '--params-file', team, '--no-simulator',
                                    '--start-leader', '--duration', str(RUN_S),
                                    '--output', str(out), '--domain-id', str(domain),
                                    '--no-progress'],
                             env=env, capture_output=True, text=True, timeout=120, cwd=ROOT)
    finally:
        plant_code = stop_plant(plant)
        release_domain(domain)
    assert run.returncode == 0, run.stdout + run.stderr
    assert 'team_guard: team released' in run.stdout, run.stdout
    assert plant_code == 0, record.with_suffix('.log').read_text()
    ext = dict(np.load(record))
    scenario = Scenario.load(1, extra=[team])
    rho, theta = scenario.formation()
    assert list(ext['robots']) == scenario.robots == ['follower_1', 'follower_2']
    stamps = ext['stamps_ns']
    e = formation_error(ext['poses'], rho, theta, leader_at(ext['references'], stamps))
    # the bringup stops the leader and the followers at once (SIGINT): the team ran
    # until the last reference
    end = ext['references'][:, 0].max()
    return {'ext': ext, 'e': e, 'norm': np.linalg.norm(e, axis=2), 'stamps': stamps,
            'end': end, 'out': out}


def converged(result):
    """Return whether every follower is within 0.1 m of its slot in the last second."""
    stamps, end = result['stamps'], result['end']
    last = (stamps > end - 1.5e9) & (stamps <= end - 0.5e9)
    assert np.count_nonzero(last) > 25
    return np.all(result['norm'][last] < 0.1), result['norm'][last].max(axis=0)


def tracking(result):
    """
    Return the rms formation error norm per follower from 6 s after the leader moved.

    Counted from the leader's first moving reference, not from the plant's first pose:
    how long the bringup takes to start the leader and arm the team varies from run to
    run on a loaded machine, and would move the window into the re-approach.
    """
    stamps, end, refs = result['stamps'], result['end'], result['ext']['references']
    moving = refs[np.hypot(refs[:, 3], refs[:, 4]) > 1e-9, 0]
    assert moving.size, 'the leader never moved'
    window = (stamps > moving.min() + 6e9) & (stamps <= end - 0.5e9)
    assert np.count_nonzero(window) > 250   # > 5 s of the 16 s
    return np.sqrt(np.mean(np.square(result['norm'][window]), axis=0))


@pytest.fixture(scope='module')
def clean_run(tmp_path_factory):
    return run_team(tmp_path_factory.mktemp('clean'))


@pytest.mark.ros
@pytest.mark.timeout(150)
def test_no_simulator_team_converges_on_external_plant_and_bag_metrics_match(clean_run):
    result = clean_run
    e_ext, stamps, out = result['e'], result['stamps'], result['out']
    series, _info = read_series(out / 'bag')
    bag_s = (series['stamp_ns'] - stamps[0]) * 1e-9   # the team ran while the bag recorded
    assert bag_s[-1] > 10.0, f'the team ran only {bag_s[-1]:.1f} s'
    ok, worst = converged(result)
    assert ok, worst
    assert np.all(result['norm'][0] > 1.0)   # ... from well outside it (scenario 1's start)
    # the bag the bringup recorded says the same as the plant's own record
    metrics = json.loads((out / 'metrics.json').read_text())
    index = np.searchsorted(stamps, series['stamp_ns'])
    assert np.array_equal(stamps[index], series['stamp_ns'])   # every bag step is one of ours
    sent = (stamps >= series['stamp_ns'][0]) & (stamps <= series['stamp_ns'][-1])
    assert len(index) > 0.9 * np.count_nonzero(sent)   # best effort may lose a few
    k0 = len(index) - metrics['window']['samples']   # the metrics' valid window
    # it starts at the first pose the bag's first leader reference covers: the external
    # plant publishes before the bringup starts the leader, whose start-up took from
    # 0.3 s to 2.3 s (14 to 115 poses) on the 2-core VM
    references = read_messages(out / 'bag', [REFERENCE.name])[REFERENCE.name]
    first = min(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                for _recv, msg in references)
    assert k0 == np.searchsorted(series['stamp_ns'], first)
    assert (series['stamp_ns'][-1] - series['stamp_ns'][k0]) * 1e-9 > 8.0   # most of the run
    e_bag_steps = e_ext[index[k0:]]
    # the same float64 numbers (quaternion round trip ~1e-16): equal to rounding when the
    # bag holds every step; a lost best-effort pose (the bag holds the previous one)
    # moves an rms by far less than 1e-3 of it
    tol = {'abs': 1e-6} if len(index) == np.count_nonzero(sent) else {'rel': 1e-3}
    for i, follower in enumerate(metrics['followers']):
        for j, key in enumerate(('rms_e1', 'rms_e2')):
            ours = float(np.sqrt(np.mean(np.square(e_bag_steps[:, i, j]))))
            assert follower[key] == pytest.approx(ours, **tol), (follower['name'], key)


@pytest.mark.ros
@pytest.mark.timeout(150)
def test_repeated_and_swapped_poses_give_no_zero_volts_and_the_same_tracking(clean_run,
                                                                             tmp_path):
    # 5 % of the poses sent twice, 5 % exchanged with the next one (best effort, mocap)
    result = run_team(tmp_path, '--repeat', '0.05', '--swap', '0.05', '--seed', '3')
    zero = result['ext']['zero_ns']
    while_running = zero[zero[:, 1] < result['end'] - 200_000_000]
    assert len(while_running) == 0, while_running   # not one zero-voltage pulse
    ok, worst = converged(result)
    assert ok, worst
    clean, disturbed = tracking(clean_run), tracking(result)
    assert np.all(disturbed < clean + TRACKING_TOL), (clean, disturbed)
