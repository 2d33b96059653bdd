"""
Remaps that keep working (issue #19 item 5): a lab-style run with its own topic names.

An independent robot driver (test/external_plant.py) publishes the robots' poses on
``/mocap/<robot>/pose`` and listens for their commands on ``/<robot>/base/commands``,
as a mocap bridge and a ros2_control forward command controller do; nothing publishes
on the contract topics ``/<robot>/pose`` and ``/<robot>/wheel_voltages``.
``wmr-formation run --no-simulator --remap ...`` (with the visualizer) must then run
to its end (the base station waits for the remapped voltage publishers, which took
60 s and aborted before), record the real topics with the team info naming them, and
give a bag that ``metrics``, ``plot``, ``parity`` and ``identify`` (its reader) read.
"""

import json
from pathlib import Path
import subprocess
import sys
import time

from conftest import make_ros_env, next_domain_id, release_domain
import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from test_ros_no_simulator import start_plant, stop_plant, two_robot_file

from wmr_formation_ros.core.timing import stamp_ns
from wmr_formation_ros.records.bag import read_info, read_messages, read_series, read_tracks

# the real-time tier (issue #20): wall-clock DDS timing, `make test-realtime`
pytestmark = pytest.mark.realtime

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, '-m', 'wmr_formation_ros.cli']
ROBOTS = ['follower_1', 'follower_2']
RUN_S = 12.0   # s of wall clock the bringup runs once the leader is up
POSE = '/mocap/{robot}/pose'
COMMANDS = '/{robot}/base/commands'
REMAPS = [a for r in ROBOTS for a in (
    '--remap', f'{r}:pose:={POSE.format(robot=r)}',
    '--remap', f'{r}:wheel_voltages:=base/commands')]   # relative: /<robot>/base/commands


@pytest.fixture(scope='module')
def lab_run(tmp_path_factory):
    """Run the remapped team; return its outputs, the markers drawn and the plant's record."""
    from ros_test_utils import ProbeNode
    from visualization_msgs.msg import MarkerArray
    tmp = tmp_path_factory.mktemp('remapped')
    domain = next_domain_id()
    env = make_ros_env(tmp / 'ros_log', domain)
    out, record = tmp / 'out', tmp / 'plant.npz'
    team = str(two_robot_file(tmp))
    plant = start_plant(env, record, '--params-file', team, '--pose-topic', POSE,
                        '--voltage-topic', COMMANDS)
    markers = []
    log = open(tmp / 'run.log', 'w')
    try:
        start = time.monotonic()
        run = subprocess.Popen(CLI + ['run', '1', '--params-file', team, '--no-simulator',
                                      '--start-leader', '--duration', str(RUN_S),
                                      '--output', str(out), '--domain-id', str(domain),
                                      '--no-progress', '--visualize', *REMAPS],
                               env=env, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
        with ProbeNode(env) as probe:
            probe.node.create_subscription(MarkerArray, '/formation/markers',
                                           markers.append, 10)
            while run.poll() is None and time.monotonic() - start < 110:
                probe.spin_for(0.25)
        code = run.wait(20)
        wall = time.monotonic() - start
    finally:
        if run.poll() is None:
            run.kill()
        log.close()
        plant_code = stop_plant(plant)
        release_domain(domain)
    text = (tmp / 'run.log').read_text()
    assert code == 0, text
    assert plant_code == 0, record.with_suffix('.log').read_text()
    return {'out': out, 'bag': out / 'bag', 'markers': markers, 'ext': dict(np.load(record)),
            'log': text, 'wall': wall, 'env': env}


def cli(env, *args, timeout=120):
    """Run ``wmr-formation ARGS`` and return the completed process (check: exit 0)."""
    proc = subprocess.run(CLI + list(args), env=env, capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc


@pytest.mark.ros
@pytest.mark.timeout(180)
def test_remapped_lab_run_ends_normally_with_its_report(lab_run):
    out = lab_run['out']
    assert 'no publisher on' not in lab_run['log']
    assert 'every follower armed; leader started' in lab_run['log']
    # the team came up at once (before: the wait for /<robot>/wheel_voltages ran 60 s)
    assert lab_run['wall'] < RUN_S + 45.0, lab_run['wall']
    for name in ('metrics.json', 'series.npz', 'fig5.png', 'overview.png'):
        assert (out / name).is_file(), name
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['window']['samples'] > 200
    for follower in metrics['followers']:
        assert np.isfinite(follower['rms_e1']) and np.isfinite(follower['rms_e2'])


@pytest.mark.ros
@pytest.mark.timeout(180)
def test_the_bag_holds_the_real_topics_and_the_team_info_names_them(lab_run):
    bag = lab_run['bag']
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    for robot in ROBOTS:
        assert counts.get(POSE.format(robot=robot), 0) > 200, counts
        assert counts.get(COMMANDS.format(robot=robot), 0) > 200, counts
        assert f'/{robot}/pose' not in counts and f'/{robot}/wheel_voltages' not in counts
    info = read_info(bag)
    assert info['topics']['follower_2'] == {'pose': '/mocap/follower_2/pose',
                                            'wheel_voltages': '/follower_2/base/commands',
                                            'controller_state': '/follower_2/controller_state'}
    assert info['remaps'] == [REMAPS[k] for k in range(1, len(REMAPS), 2)]
    # the poses in the bag are the driver's own, and the commands the followers sent
    series, _info = read_series(bag)
    ext = lab_run['ext']
    index = np.searchsorted(ext['stamps_ns'], series['stamp_ns'])
    assert np.array_equal(ext['stamps_ns'][index], series['stamp_ns'])
    # every pose message in the bag is the driver's own at its stamp (the series holds the
    # previous pose where the recorder lost one: once at the end of a run on a loaded machine)
    messages = read_messages(bag)
    for i, robot in enumerate(ROBOTS):
        stamps = np.array([stamp_ns(m.header.stamp.sec, m.header.stamp.nanosec)
                           for _recv, m in messages[POSE.format(robot=robot)]])
        xy = np.array([[m.pose.position.x, m.pose.position.y]
                       for _recv, m in messages[POSE.format(robot=robot)]])
        at = np.searchsorted(ext['stamps_ns'], stamps)
        assert np.array_equal(ext['stamps_ns'][at], stamps)
        assert np.allclose(xy, ext['poses'][at][:, i, :2], atol=1e-12)
    assert np.isfinite(series['pose_measured']).all()
    moving = np.isfinite(series['u']).all(axis=(1, 2)) & (np.abs(series['u']).max(axis=(1, 2))
                                                          > 0.1)
    assert np.count_nonzero(moving) > 200


@pytest.mark.ros
@pytest.mark.timeout(180)
def test_the_visualizer_drew_the_remapped_poses(lab_run):
    drawn = {m.id for msg in lab_run['markers'] for m in msg.markers if m.ns == 'robots'}
    assert drawn == {0, 1}, f'{len(lab_run["markers"])} marker arrays, robots drawn: {drawn}'


@pytest.mark.ros
@pytest.mark.timeout(180)
def test_metrics_plot_parity_and_identify_read_the_remapped_bag(lab_run, tmp_path):
    bag, env = lab_run['bag'], lab_run['env']
    recomputed = tmp_path / 'metrics.json'
    cli(env, 'metrics', str(bag), '--output', str(recomputed))
    again = json.loads(recomputed.read_text())
    report = json.loads((lab_run['out'] / 'metrics.json').read_text())
    for ours, theirs in zip(again['followers'], report['followers']):
        for key in ('rms_e1', 'rms_e2'):
            assert np.isfinite(ours[key]) and ours[key] == pytest.approx(theirs[key])
    cli(env, 'plot', str(bag), '--output', str(tmp_path / 'plots'))
    assert (tmp_path / 'plots' / 'fig5.png').is_file()
    cli(env, 'parity', str(bag), '--no-figures', '--output', str(tmp_path / 'parity'))
    parity = json.loads((tmp_path / 'parity' / 'parity.json').read_text())['robots']
    for robot in ROBOTS:   # the voltages replayed through the model along the mocap poses
        short = parity[robot]['nominal']['0.5']
        assert short['windows'] > 10 and np.isfinite(short['rms_position_error_m'])
    # what identify reads (the whole fit takes 95 s on this 2-core machine: not run here)
    raw = read_tracks([bag])
    for robot in ROBOTS:
        track = raw['tracks'][robot]
        assert track['topics'] == {'pose': POSE.format(robot=robot),
                                   'wheel_voltages': COMMANDS.format(robot=robot)}
        assert len(track['pose']) > 200 and len(track['u']) > 200


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_the_recorder_subscribes_the_real_names_with_the_pose_sources_type(ros_env):
    from wmr_formation_ros.bringup.monitor import Monitor
    from wmr_formation_ros.interface.remaps import team_topics
    topics = team_topics(ROBOTS, ['follower_1:pose:=/odom/follower_1',
                                  'follower_2:wheel_voltages:=base/commands'], simulator=False)
    monitor = Monitor(int(ros_env['ROS_DOMAIN_ID']), ROBOTS, False, progress=False,
                      topics=topics, pose_types={'follower_1': 'nav_msgs/msg/Odometry'})
    try:
        assert monitor.topics['/odom/follower_1'].msgtype == 'nav_msgs/msg/Odometry'
        assert monitor.topics['/follower_2/pose'].msgtype == 'geometry_msgs/msg/PoseStamped'
        assert '/follower_1/pose' not in monitor.topics
        assert sorted(monitor.followers_publishing()) == [
            '/follower_1/controller_state', '/follower_1/wheel_voltages',
            '/follower_2/base/commands', '/follower_2/controller_state']
    finally:
        monitor.close()
