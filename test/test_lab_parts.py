"""
Issue #14 §1 without DDS: remaps, ``--only`` parts, launch file, network.

Per-robot remaps, ``--only`` parts, the launch equivalent, follower_team
arguments, and which network a bringup uses.
"""

import importlib.util
from pathlib import Path
import sys

import pytest

from wmr_formation_ros.bringup.team import (launch_node_kwargs, parse_remap, Remap, select_parts,
                                            team_specs)
from wmr_formation_ros.nodes.follower_team import remaps_from, robots_from

ROOT = Path(__file__).resolve().parents[1]
MOCAP = 'follower_1:pose:=/vrpn_mocap/robot1/pose'
ROBOTS = ['follower_1', 'follower_2', 'follower_3', 'follower_4']


def test_a_remap_names_robot_source_and_target():
    assert parse_remap(MOCAP) == Remap('follower_1', 'pose', '/vrpn_mocap/robot1/pose')
    for bad in ('pose:=/x', 'follower_1:pose', 'follower_1:pose:=', ':pose:=/x'):
        with pytest.raises(ValueError, match='ROBOT:FROM:=TO'):
            parse_remap(bad)
    with pytest.raises(ValueError, match='not a robot of the team'):
        team_specs('1', simulator=False, remaps=['robot9:pose:=/x'])


def test_a_remap_reaches_that_follower_only():
    specs = {s.fqn: s for s in team_specs('1', simulator=False, remaps=[MOCAP])}
    args = specs['/follower_1/follower_controller'].ros_args()
    assert ['-r', 'pose:=/vrpn_mocap/robot1/pose'] == args[4:6]
    assert 'pose:=/vrpn_mocap/robot1/pose' not in specs['/follower_2/follower_controller'] \
        .ros_args()
    kwargs = launch_node_kwargs(specs['/follower_1/follower_controller'])
    assert kwargs['remappings'] == [('pose', '/vrpn_mocap/robot1/pose')]
    assert 'remappings' not in launch_node_kwargs(specs['/follower_2/follower_controller'])


def test_in_a_follower_team_the_remap_is_an_argument_of_that_node():
    team = [s for s in team_specs('1', simulator=False, remaps=[MOCAP],
                                  followers_per_process=2) if s.executable == 'follower_team']
    assert team[0].arguments == ('follower_1', 'follower_2',
                                 'follower_1:pose=/vrpn_mocap/robot1/pose')
    assert team[1].arguments == ('follower_3', 'follower_4')
    argv = ['follower_team', *team[0].arguments, '--ros-args', '-p', 'lockstep:=false']
    assert robots_from(argv) == ['follower_1', 'follower_2']
    assert remaps_from(argv) == {'follower_1': [('pose', '/vrpn_mocap/robot1/pose')]}


def test_hardware_teams_start_disarmed_with_a_paused_leader_simulated_ones_armed():
    hardware = {s.fqn: dict(s.parameters) for s in team_specs('1', simulator=False)}
    assert hardware['/virtual_leader']['autostart'] is False
    assert 'arm_on_start' not in hardware['/follower_1/follower_controller']
    simulated = {s.fqn: dict(s.parameters) for s in team_specs('1', lockstep=True)}
    assert simulated['/follower_1/follower_controller']['arm_on_start'] is True
    assert 'autostart' not in simulated['/virtual_leader']


def test_only_keeps_the_named_parts_with_the_same_parameters():
    specs = team_specs('1', simulator=True, remaps=[MOCAP])
    base = select_parts(specs, ['simulator', 'leader', 'recorder'], ROBOTS)
    assert [s.executable for s in base] == ['plant_simulator', 'virtual_leader']
    robot = select_parts(specs, ['follower_2'], ROBOTS)
    assert [s.fqn for s in robot] == ['/follower_2/follower_controller']
    assert robot[0] == next(s for s in specs if s.fqn == '/follower_2/follower_controller')
    grouped = select_parts(team_specs('1', remaps=[MOCAP], followers_per_process=4),
                           ['follower_1', 'follower_3'], ROBOTS)
    assert [s.arguments for s in grouped] == [
        ('follower_1', 'follower_3', 'follower_1:pose=/vrpn_mocap/robot1/pose')]
    with pytest.raises(ValueError, match="unknown part.*'folower_2'"):
        select_parts(specs, ['folower_2'], ROBOTS)


def test_the_launch_file_takes_only_and_remap(monkeypatch):
    spec = importlib.util.spec_from_file_location('formation_launch_parts',
                                                  ROOT / 'launch' / 'formation.launch.py')
    for name in ('launch', 'launch.actions', 'launch.substitutions', 'launch_ros',
                 'launch_ros.actions'):
        module = type(sys)(name)
        for attr in ('LaunchDescription', 'DeclareLaunchArgument', 'OpaqueFunction',
                     'LaunchConfiguration', 'Node'):
            setattr(module, attr, object)
        monkeypatch.setitem(sys.modules, name, module)
    launch_file = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(launch_file)
    nodes = launch_file.node_kwargs('1', 'default', 'false', 'false', 'false', '',
                                    only='follower_1,leader', remap=MOCAP)
    assert [(n.get('namespace'), n['executable']) for n in nodes] == [
        (None, 'virtual_leader'), ('/follower_1', 'follower_controller')]
    assert nodes[1]['remappings'] == [('pose', '/vrpn_mocap/robot1/pose')]


def test_simulation_isolates_whatever_the_caller_set(tmp_path):
    from wmr_formation_ros.bringup.network import network_env
    caller = {'ROS_DOMAIN_ID': '42', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
              'ROS_STATIC_PEERS': '192.168.10.11', 'PATH': '/usr/bin'}
    env, network = network_env(True, tmp_path, 17, base=caller)
    assert env['ROS_DOMAIN_ID'] == '17' and env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 'ROS_STATIC_PEERS' not in env and network.isolated
    assert 'isolated simulation' in network.describe()


def test_hardware_keeps_the_caller_s_network(tmp_path):
    from wmr_formation_ros.bringup.network import network_env
    caller = {'ROS_DOMAIN_ID': '42', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
              'ROS_STATIC_PEERS': '192.168.10.11;192.168.10.12', 'PATH': '/usr/bin'}
    env, network = network_env(False, tmp_path, base=caller)
    assert env['ROS_DOMAIN_ID'] == '42' and env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
    assert env['ROS_STATIC_PEERS'] == '192.168.10.11;192.168.10.12'
    assert 'ROS_DOMAIN_ID=42' in network.describe() and 'static' not in network.describe()
    assert "caller's network" in network.describe()
    env, network = network_env(False, tmp_path, 7, base={'PATH': '/usr/bin'})
    assert env['ROS_DOMAIN_ID'] == '7' and 'ROS_AUTOMATIC_DISCOVERY_RANGE' not in env
    assert network.discovery_range == 'SUBNET'   # ROS' default, stated


@pytest.mark.parametrize('args, message', [
    (['--realtime', '--only', 'folower_2'], "unknown part(s) ['folower_2']"),
    (['--only', 'follower_2'], '--only needs --realtime or --no-simulator'),
    (['--no-simulator', '--remap', 'robot7:pose:=/x'], "'robot7' is not a robot"),
    (['--no-simulator', '--remap', 'follower_1:pose'], 'a remap is ROBOT:FROM:=TO'),
])
def test_run_refuses_bad_parts_and_remaps_in_one_line(tmp_path, args, message):
    import subprocess
    proc = subprocess.run([sys.executable, '-m', 'wmr_formation_ros.cli', 'run', '1', *args,
                           '--output', str(tmp_path), '--no-progress'],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr
    assert 'Traceback' not in proc.stderr


def test_a_lab_file_on_hardware_brings_the_team_guard_with_the_remaps():
    lab = str(Path(__file__).resolve().parents[1] / 'config' / 'lab_example.yaml')
    specs = team_specs(lab, simulator=False, remaps=['robot_1:pose:=/mocap/r1/pose'])
    guard = [s for s in specs if s.executable == 'team_guard']
    assert len(guard) == 1 and guard[0].remaps == (('/robot_1/pose', '/mocap/r1/pose'),)
    assert not any(s.executable == 'team_guard' for s in team_specs(lab, simulator=True))
    assert not any(s.executable == 'team_guard' for s in team_specs('1', simulator=False))
    assert [s.executable for s in select_parts(specs, ['guard'], ['robot_1'])] == ['team_guard']
