"""The bringup gives filtering followers their neighbours and the neighbours' remaps (#22)."""

from wmr_formation_ros.bringup.team import team_specs

ROBOTS = ('follower_1', 'follower_2', 'follower_3', 'follower_4')
REMAP = 'follower_2:pose:=/vrpn_mocap/robot2/pose'


def _file(tmp_path, body, name='safety.yaml'):
    path = tmp_path / name
    path.write_text(body)
    return str(path)


def _on(tmp_path):
    return _file(tmp_path, '/**:\n  ros__parameters:\n    safety:\n      enabled: true\n')


def _followers(specs):
    return {s.namespace.strip('/'): s for s in specs if s.executable == 'follower_controller'}


def test_with_the_filter_every_follower_hears_the_team_where_its_followers_do(tmp_path):
    specs = _followers(team_specs(1, extra=(_on(tmp_path),), remaps=(REMAP,)))
    assert sorted(specs) == list(ROBOTS)
    for robot, spec in specs.items():
        assert ('safety.neighbours', ROBOTS) in spec.parameters, robot
    # follower_2's own pose moved: the others hear it there, follower_2 keeps its own remap
    assert ('/follower_2/pose', '/vrpn_mocap/robot2/pose') in specs['follower_1'].remaps
    assert ('/follower_2/pose', '/vrpn_mocap/robot2/pose') in specs['follower_4'].remaps
    assert specs['follower_2'].remaps == (('pose', '/vrpn_mocap/robot2/pose'),)
    assert '/follower_2/pose:=/vrpn_mocap/robot2/pose' in ' '.join(
        specs['follower_3'].ros_args())


def test_a_follower_team_process_gets_the_same_per_node_remaps(tmp_path):
    specs = team_specs(1, extra=(_on(tmp_path),), remaps=(REMAP,), followers_per_process=2)
    teams = [s for s in specs if s.executable == 'follower_team']
    assert len(teams) == 2
    arguments = [a for s in teams for a in s.arguments]
    assert 'follower_1:/follower_2/pose=/vrpn_mocap/robot2/pose' in arguments
    assert 'follower_3:/follower_2/pose=/vrpn_mocap/robot2/pose' in arguments
    assert not any(a.startswith('follower_2:/follower_2/') for a in arguments)
    assert all(('safety.neighbours', ROBOTS) in s.parameters for s in teams)


def test_without_the_filter_or_with_listed_neighbours_the_bringup_adds_nothing(tmp_path):
    for spec in _followers(team_specs(1, remaps=(REMAP,))).values():
        assert not any(name == 'safety.neighbours' for name, _v in spec.parameters)
        assert not any(source.startswith('/') for source, _t in spec.remaps)
    listed = _file(tmp_path, '/**:\n  ros__parameters:\n    safety:\n      enabled: true\n'
                   '      neighbours: [follower_2]\n', 'listed.yaml')
    for spec in _followers(team_specs(1, extra=(listed,))).values():
        assert not any(name == 'safety.neighbours' for name, _v in spec.parameters)
