"""The operator subcommands' ROS-free parts: finding the followers, the status lines."""

import pytest

from wmr_formation_ros.cli import build_parser
from wmr_formation_ros.tools.team_control import (awaited_statuses, followers_of,
                                                  status_lines)


def test_followers_are_found_by_their_arm_services():
    names = ['/follower_2/follower_controller/arm', '/follower_1/follower_controller/arm',
             '/follower_1/follower_controller/disarm', '/virtual_leader/start',
             '/lab/r3/follower_controller/arm', '/follower_1/follower_controller/arm']
    assert followers_of(names) == ['follower_1', 'follower_2', 'lab/r3']


def test_status_lines_list_followers_then_leader_and_guard():
    statuses = {
        'follower_2/follower_controller': (0, 'disarmed: ready, call ~/arm',
                                           {'state': 'disarmed', 'armed': 'false',
                                            'team_stop': 'false'}),
        'follower_1/follower_controller': (2, 'failsafe: no pose for 0.6 s',
                                           {'state': 'failsafe', 'armed': 'true',
                                            'team_stop': 'false'}),
        'virtual_leader': (1, 'paused: team stop (/team/estop)', {'state': 'paused'}),
        'plant_simulator': (0, 'ok', {}),
    }
    lines = status_lines(statuses)
    assert len(lines) == 3
    assert lines[0].startswith('follower_1') and 'failsafe' in lines[0] \
        and 'armed=true' in lines[0] and 'no pose for 0.6 s' in lines[0]
    assert lines[1].startswith('follower_2') and 'disarmed' in lines[1]
    assert lines[2].startswith('virtual_leader') and 'team stop' in lines[2]


@pytest.mark.parametrize('command', ['stop', 'arm', 'start', 'status', 'heartbeat'])
def test_every_operator_subcommand_parses(command):
    args = build_parser().parse_args([command, '--domain-id', '7'])
    assert args.domain_id == 7 and callable(args.func)


def test_a_bad_rate_is_refused_in_one_line(capsys):
    with pytest.raises(SystemExit) as exit_info:
        build_parser().parse_args(['heartbeat', '--rate', '0'])
    assert exit_info.value.code == 2
    assert 'must be a positive number' in capsys.readouterr().err


def test_status_waits_for_the_leader_and_guard_only_when_they_run():
    # found in stress run 10 of 2026-12-17: under a 2-core load the leader's 1 Hz report
    # came after the listening window and `wmr-formation status` printed no leader line
    nodes = ['follower_controller', 'virtual_leader', 'plant_simulator', '_ros2cli_1']
    assert awaited_statuses(['follower_1', 'follower_2'], nodes) == [
        'follower_1/follower_controller', 'follower_2/follower_controller', 'virtual_leader']
    assert awaited_statuses(['follower_1'], ['follower_controller', 'team_guard']) == [
        'follower_1/follower_controller', 'team_guard']
    assert awaited_statuses([], []) == []
