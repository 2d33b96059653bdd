"""Bringup, recording, launch wrapper and visualizer: real processes over DDS."""

import importlib.util
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
import types

from conftest import make_ros_env, next_domain_id
import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores
from wmr_formation_ros.bringup.team import launch_node_kwargs, team_specs
import yaml

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, '-m', 'wmr_formation_ros.cli']
TWO_ROBOTS = {'/**': {'ros__parameters': {'robots': ['follower_1', 'follower_2']}}}
# lockstep: bag and simulator record hold the same float64 numbers (poses as
# quaternions, |yaw error| ~1e-16; leader reference extrapolation identical), so the
# metrics agree to rounding; 1e-6 leaves room for summation order only.
METRICS_TOL = 1e-6
TABLE = ('rms_e1', 'rms_e2', 'rms_u1', 'rms_u2', 'max_abs_u_applied', 'settling_time_s')


def team_processes(domain_id):
    """Pids of live node processes of this package on ROS domain ``domain_id``."""
    found = []
    for proc in Path('/proc').iterdir():
        if not proc.name.isdigit():
            continue
        try:
            env = (proc / 'environ').read_bytes().split(b'\0')
            cmd = (proc / 'cmdline').read_bytes()
        except OSError:
            continue
        if f'ROS_DOMAIN_ID={domain_id}'.encode() in env and b'wmr_formation_ros.nodes' in cmd:
            found.append(int(proc.name))
    return found


def two_robot_file(tmp_path):
    path = tmp_path / 'two_robots.yaml'
    path.write_text(yaml.safe_dump(TWO_ROBOTS))
    return path


def _stub_launch():
    """Stand-ins of launch / launch_ros that record their arguments."""
    class Recorder:
        def __init__(self, *args, **kwargs):
            self.args, self.kwargs = args, kwargs

    class Configuration(Recorder):
        def perform(self, context):
            return context[self.args[0]]

    mods = {name: types.ModuleType(name) for name in (
        'launch', 'launch.actions', 'launch.substitutions', 'launch_ros', 'launch_ros.actions')}
    mods['launch'].LaunchDescription = Recorder
    mods['launch.actions'].DeclareLaunchArgument = Recorder
    mods['launch.actions'].OpaqueFunction = Recorder
    mods['launch.substitutions'].LaunchConfiguration = Configuration
    mods['launch_ros.actions'].Node = Recorder
    return mods


def test_launch_wrapper_matches_bringup(monkeypatch, tmp_path):
    for name, module in _stub_launch().items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location('formation_launch',
                                                  ROOT / 'launch' / 'formation.launch.py')
    launch_file = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(launch_file)
    description = launch_file.generate_launch_description()
    actions = description.args[0]
    defaults = {a.args[0]: a.kwargs['default_value'] for a in actions[:-1]}
    assert set(defaults) == {'config', 'variant', 'simulator', 'lockstep', 'visualizer',
                             'duration', 'only', 'remap', 'team_transport'}
    team = launch_file.node_kwargs('1', 'default', 'true', 'true', 'false',
                                   team_transport='true')
    assert [n['executable'] for n in team] == ['plant_simulator', 'virtual_leader'] + \
        ['follower_team'] * 4
    assert all(n['parameters'][-1].get('team_transport') is True for n in team[2:])
    cases = [{'config': '1', 'variant': 'default', 'simulator': 'true', 'lockstep': 'true',
              'visualizer': 'true', 'duration': '12.5', 'only': '', 'remap': '',
              'team_transport': 'false'},
             {'config': '2', 'variant': 'paper', 'simulator': 'false', 'lockstep': 'false',
              'visualizer': 'false', 'duration': '', 'only': '', 'remap': '',
              'team_transport': 'false'}]
    for case in cases:
        nodes = actions[-1].kwargs['function'](case)
        specs = team_specs(case['config'], case['variant'], case['simulator'] == 'true',
                           case['lockstep'] == 'true',
                           float(case['duration']) if case['duration'] else None,
                           visualizer=case['visualizer'] == 'true')
        assert [n.kwargs for n in nodes] == [launch_node_kwargs(s) for s in specs]
        names = [(n.kwargs.get('namespace', ''), n.kwargs['name']) for n in nodes]
        robots = [f'/follower_{i}' for i in range(1, 5)]
        expected = ([('', 'plant_simulator')] if case['simulator'] == 'true' else []) + \
            [('', 'virtual_leader')] + [(r, 'follower_controller') for r in robots] + \
            ([('', 'formation_visualizer')] if case['visualizer'] == 'true' else [])
        assert names == expected
        for node, s in zip(nodes, specs):   # the bringup's command line says the same
            cmd = s.command()
            assert cmd[2] == f'wmr_formation_ros.nodes.{node.kwargs["executable"]}'
            files = [cmd[i + 1] for i, a in enumerate(cmd) if a == '--params-file']
            assert files == [p for p in node.kwargs['parameters'] if isinstance(p, str)]
    sim = team_specs('1', lockstep=True, duration=3.0)[0]
    assert dict(sim.parameters) == {'mode': 'lockstep', 'duration': 3.0}
    assert ['-p', 'mode:=lockstep'] == sim.ros_args()[-4:-2]
    with pytest.raises(ValueError):
        team_specs('1', simulator=False, lockstep=True)


@pytest.fixture(scope='module')
def lockstep_run(tmp_path_factory):
    """Run a 2-follower team over ROS 2 in lockstep for 3 s, recording a bag."""
    tmp = tmp_path_factory.mktemp('run')
    domain = next_domain_id()
    env = make_ros_env(tmp / 'ros_log', domain)
    out, bag = tmp / 'out', tmp / 'bag'
    cmd = CLI + ['run', '1', '--params-file', str(two_robot_file(tmp)), '--duration', '3',
                 '--record', str(bag), '--output', str(out), '--domain-id', str(domain),
                 '--visualize', '--no-progress']
    start = time.monotonic()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=80, cwd=ROOT)
    return {'proc': proc, 'out': out, 'bag': bag, 'domain': domain, 'env': env, 'tmp': tmp,
            'wall': time.monotonic() - start}


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_run_lockstep_records_and_stops_cleanly(lockstep_run):
    proc, out, bag = lockstep_run['proc'], lockstep_run['out'], lockstep_run['bag']
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert team_processes(lockstep_run['domain']) == []   # no orphans
    metrics = json.loads((out / 'metrics.json').read_text())
    assert [f['name'] for f in metrics['followers']] == ['follower_1', 'follower_2']
    assert metrics['samples'] == 150
    assert 'rms_e1' in proc.stdout and 'mean' in proc.stdout   # Table II-style summary
    for name in ('fig5.png', 'overview.png'):
        assert (out / name).stat().st_size > 10_000
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['storage_identifier'] == 'mcap' and meta['version'] == 9
    topics = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    for robot in ('follower_1', 'follower_2'):
        assert topics[f'/{robot}/ground_truth']['message_count'] == 150
        assert topics[f'/{robot}/pose']['topic_metadata']['type'] == \
            'geometry_msgs/msg/PoseStamped'
        assert topics[f'/{robot}/pose']['topic_metadata']['offered_qos_profiles'][0][
            'reliability'] == 'best_effort'
    assert topics['/leader/reference']['topic_metadata']['offered_qos_profiles'][0][
        'durability'] == 'transient_local'
    store = get_typestore(Stores.ROS2_JAZZY)
    last = {}
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic.endswith('/wheel_voltages')]
        for conn, _t, raw in reader.messages(connections=conns):
            last[conn.topic] = store.deserialize_cdr(raw, conn.msgtype).data
    assert sorted(last) == ['/follower_1/wheel_voltages', '/follower_2/wheel_voltages']
    for data in last.values():   # the followers stopped the wheels on SIGINT
        assert list(data) == [0.0, 0.0]


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_bag_metrics_and_plots(lockstep_run, tmp_path):
    assert lockstep_run['proc'].returncode == 0
    env, bag, out = lockstep_run['env'], lockstep_run['bag'], lockstep_run['out']
    recomputed = tmp_path / 'metrics.json'
    subprocess.run(CLI + ['metrics', str(bag), '--output', str(recomputed)], env=env,
                   check=True, capture_output=True, timeout=60)
    ours = json.loads((out / 'metrics.json').read_text())
    theirs = json.loads(recomputed.read_text())
    for a, b in zip(ours['followers'], theirs['followers']):
        assert a['name'] == b['name']
        for key in TABLE:
            assert b[key] == pytest.approx(a[key], abs=METRICS_TOL), (a['name'], key)
    assert theirs['samples'] == ours['samples']
    subprocess.run(CLI + ['plot', str(bag), '--output', str(tmp_path / 'bag_plots')], env=env,
                   check=True, capture_output=True, timeout=60)
    offline = tmp_path / 'offline'
    subprocess.run(CLI + ['simulate', '--duration', '2', '--no-figures', '--output',
                          str(offline)], env=env, check=True, capture_output=True, timeout=60)
    subprocess.run(CLI + ['plot', str(offline)], env=env, check=True, capture_output=True,
                   timeout=60)
    for png in (tmp_path / 'bag_plots' / 'fig5.png', tmp_path / 'bag_plots' / 'overview.png',
                offline / 'fig5.png', offline / 'overview.png'):
        assert png.stat().st_size > 10_000, png


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_sigint_stops_realtime_team(tmp_path):
    domain = next_domain_id()
    env = make_ros_env(tmp_path / 'ros_log', domain)
    out = tmp_path / 'out'
    proc = subprocess.Popen(CLI + ['run', '1', '--params-file', str(two_robot_file(tmp_path)),
                                   '--realtime', '--duration', '100', '--output', str(out),
                                   '--domain-id', str(domain), '--no-progress'],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, cwd=ROOT)
    try:
        deadline = time.monotonic() + 30
        while len(team_processes(domain)) < 4 and time.monotonic() < deadline:
            time.sleep(0.2)
        assert len(team_processes(domain)) == 4
        time.sleep(3.0)   # let it run
        proc.send_signal(signal.SIGINT)
        output = proc.communicate(timeout=40)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in team_processes(domain):
            os.kill(pid, signal.SIGKILL)
    assert proc.returncode == 0, output
    assert 'interrupted' in output
    assert team_processes(domain) == []
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['run']['interrupted'] and metrics['samples'] > 10


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_markers_carry_core_values(ros_env, tmp_path):
    from nav_msgs.msg import Odometry
    from ros_test_utils import ProbeNode
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    from visualization_msgs.msg import MarkerArray

    from wmr_formation_ros.core.formation import output
    from wmr_formation_ros.core.leader import Reference
    from wmr_formation_ros.core.simulation import Scenario
    from wmr_formation_ros.ros import qos
    from wmr_formation_ros.ros.conversions import odometry_msg, reference_to_msg

    spec = team_specs('1', visualizer=True)[-1]
    assert spec.executable == 'formation_visualizer'
    rho, theta = Scenario.load(1).formation()
    log = open(tmp_path / 'visualizer.log', 'w')
    proc = subprocess.Popen(spec.command(), env=ros_env, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    poses = np.array([[1.0, 2.0, 0.3], [-1.0, 0.5, -0.4], [0.0, -2.0, 1.0], [2.0, 2.0, 2.5]])
    leader = np.array([3.0, 1.0, 0.2])
    got = []
    try:
        with ProbeNode(ros_env) as probe:
            node = probe.node
            truth = [node.create_publisher(Odometry, f'/follower_{i + 1}/ground_truth',
                                           qos.GROUND_TRUTH) for i in range(4)]
            ref_pub = node.create_publisher(MultiDOFJointTrajectory, '/leader/reference',
                                            qos.REFERENCE_PUB)
            node.create_subscription(MarkerArray, '/formation/markers', got.append, 10)
            ref_pub.publish(reference_to_msg(Reference(0.0, leader, np.zeros(3), np.zeros(3)),
                                             10**9, 'world'))

            def ready():
                for i, pub in enumerate(truth):
                    pub.publish(odometry_msg(poses[i], [0.0, 0.0], 10**9, 'world', 'b'))
                return got and sum(m.ns == 'slots' for m in got[-1].markers) == 4
            probe.spin_until(ready, 30, 'markers with four slots')
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        log.close()
    markers = {(m.ns, m.id): m for m in got[-1].markers}
    z = output(poses, rho, theta)
    for i in range(4):
        robot = markers[('robots', i)].pose.position
        assert (robot.x, robot.y) == pytest.approx(tuple(poses[i, :2]), abs=1e-12)
        out = markers[('outputs', i)].pose.position
        assert (out.x, out.y) == pytest.approx(tuple(z[i]), abs=1e-12)
        slot = markers[('slots', i)].pose.position   # eq. (9) with z_i = leader position
        expected = leader[:2] - (z[i] - poses[i, :2])
        assert (slot.x, slot.y) == pytest.approx(tuple(expected), abs=1e-12)
        assert markers[('slots', i)].header.frame_id == 'world'
    lead = markers[('leader', 0)].pose.position
    assert (lead.x, lead.y) == pytest.approx(tuple(leader[:2]))


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_run_without_bag_reads_the_followers_state_records(lockstep_run):
    """
    Without ``--record`` the followers write their controller states at exit.

    The bringup then needs no ``controller_state`` message per step; its results
    (every metric, the controller signals of the series) equal those of the same
    lockstep run recorded through the bag.  The progress display, shown here, reads
    only ``/diagnostics`` (test_ros_monitor.py).
    """
    tmp = lockstep_run['tmp']
    domain = next_domain_id()
    env = make_ros_env(tmp / 'ros_log_nobag', domain)
    out = tmp / 'out_nobag'
    cmd = CLI + ['run', '1', '--params-file', str(two_robot_file(tmp)), '--duration', '3',
                 '--output', str(out), '--domain-id', str(domain)]   # with the progress bar
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=80, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'lockstep: 3.00/3.0 s sim' in proc.stderr, proc.stderr   # it ran to the end
    for robot in ('follower_1', 'follower_2'):
        rows = np.load(out / 'states' / f'{robot}.npy')
        assert rows.shape[0] >= 149 and np.isfinite(rows).any()
    with_bag = json.loads((lockstep_run['out'] / 'metrics.json').read_text())['followers']
    without = json.loads((out / 'metrics.json').read_text())['followers']
    for a, b in zip(with_bag, without):
        for key, value in a.items():
            if isinstance(value, float):
                assert b[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
            else:
                assert b[key] == value, key
    assert without[0]['max_w1_norm'] > 0 and without[0]['rms_velocity_estimation_error'] > 0
