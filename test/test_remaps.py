"""Resolving a follower's contract topics through ``--remap`` (ROS-free, issue #19 item 5)."""

import numpy as np
import pytest

from wmr_formation_ros.bringup.team import team_specs
from wmr_formation_ros.interface.remaps import (expand, observer_remaps, parse_remap, resolve,
                                                robot_topics, team_topics)
from wmr_formation_ros.records.bag import team_info, topic_names

ROBOTS = ['follower_1', 'follower_2']
MOCAP = ['follower_1:pose:=/mocap/follower_1/pose', 'follower_2:pose:=/mocap/follower_2/pose']
DRIVER = ['follower_1:wheel_voltages:=base/commands',
          'follower_2:wheel_voltages:=base/commands']


def test_names_expand_as_rcl_expands_them_for_a_follower():
    assert expand('pose', '/follower_1') == '/follower_1/pose'
    assert expand('/vrpn_mocap/rb1/pose', '/follower_1') == '/vrpn_mocap/rb1/pose'
    assert expand('base/commands', '/follower_1') == '/follower_1/base/commands'
    assert expand('~/commands', '/follower_1') == '/follower_1/follower_controller/commands'
    assert expand('~', '/follower_1') == '/follower_1/follower_controller'
    assert expand('/mocap/{node}/x', '/r') == '/mocap/follower_controller/x'
    assert expand('{ns}/pose_mocap', '/follower_2') == '/follower_2/pose_mocap'


@pytest.mark.parametrize('bad', ['', '/', 'a//b', 'pose/', '1pose', 'po-se', '/a/ b'])
def test_invalid_names_are_refused(bad):
    with pytest.raises(ValueError, match='not a valid topic name'):
        expand(bad, '/follower_1')


def test_a_remap_with_an_invalid_target_is_refused_with_the_flag_text():
    with pytest.raises(ValueError, match="remap 'follower_1:pose:=/mocap//pose'"):
        parse_remap('follower_1:pose:=/mocap//pose')


def test_a_remap_of_the_node_name_or_namespace_is_refused():
    with pytest.raises(ValueError, match='a remap moves a topic; __ns'):
        parse_remap('follower_1:__ns:=/robot_a')


def test_resolve_applies_only_the_robots_own_first_matching_remap():
    remaps = MOCAP + ['follower_1:pose:=/second/rule', 'follower_1:/follower_1/controller_state'
                      ':=state']
    assert resolve('pose', 'follower_1', remaps) == '/mocap/follower_1/pose'
    assert resolve('/follower_1/pose', 'follower_1', remaps) == '/mocap/follower_1/pose'
    assert resolve('pose', 'follower_2', remaps) == '/mocap/follower_2/pose'
    # an absolute FROM matches the expanded name, a relative TO lands in the namespace
    assert resolve('controller_state', 'follower_1', remaps) == '/follower_1/state'
    assert resolve('wheel_voltages', 'follower_1', remaps) == '/follower_1/wheel_voltages'
    # a rule that names another robot's topic does not touch this one
    assert resolve('pose', 'follower_2', ['follower_1:/follower_2/pose:=/x']) == \
        '/follower_2/pose'


def test_robot_topics_follow_the_remaps_but_ground_truth_stays_the_simulators():
    topics = robot_topics('follower_1', MOCAP + DRIVER + ['follower_1:ground_truth:=/gt'])
    assert topics == {'pose': '/mocap/follower_1/pose',
                      'wheel_voltages': '/follower_1/base/commands',
                      'controller_state': '/follower_1/controller_state',
                      'ground_truth': '/follower_1/ground_truth'}
    assert 'ground_truth' not in robot_topics('follower_1', simulator=False)


def test_team_topics_refuse_two_robots_on_one_topic_and_strangers():
    with pytest.raises(ValueError, match='follower_1:pose and follower_2:pose on the same '
                                         'topic /mocap/pose'):
        team_topics(ROBOTS, ['follower_1:pose:=/mocap/pose', 'follower_2:pose:=/mocap/pose'],
                    simulator=False)
    # onto another robot's contract topic: two followers would drive one motor driver
    with pytest.raises(ValueError, match='same topic /follower_2/wheel_voltages'):
        team_topics(ROBOTS, ['follower_1:wheel_voltages:=/follower_2/wheel_voltages'])
    with pytest.raises(ValueError, match=r"remap for \['follower_9'\]"):
        team_topics(ROBOTS, ['follower_9:pose:=/x'])


def test_observer_remaps_move_exactly_the_remapped_topics():
    topics = team_topics(ROBOTS, [MOCAP[0]] + DRIVER, simulator=False)
    assert observer_remaps(topics, ('pose',)) == (
        ('/follower_1/pose', '/mocap/follower_1/pose'),)
    assert observer_remaps(topics, ('pose', 'wheel_voltages')) == (
        ('/follower_1/pose', '/mocap/follower_1/pose'),
        ('/follower_1/wheel_voltages', '/follower_1/base/commands'),
        ('/follower_2/wheel_voltages', '/follower_2/base/commands'))


def test_the_visualizer_of_a_remapped_team_reads_the_real_pose_topics():
    specs = team_specs(1, simulator=False, visualizer=True, remaps=[MOCAP[0]] + DRIVER)
    visualizer = specs[-1]
    assert visualizer.executable == 'formation_visualizer'
    assert visualizer.remaps == (('/follower_1/pose', '/mocap/follower_1/pose'),)
    args = visualizer.ros_args()
    assert args[args.index('/follower_1/pose:=/mocap/follower_1/pose') - 1] == '-r'
    # in simulation the visualizer shows the simulator's ground truth: nothing to remap
    assert team_specs(1, visualizer=True, remaps=MOCAP)[-1].remaps == ()


def test_a_team_with_remaps_onto_one_topic_is_refused_before_anything_starts():
    with pytest.raises(ValueError, match='same topic'):
        team_specs(1, simulator=False, remaps=['follower_1:pose:=/p', 'follower_2:pose:=/p'])


def test_bag_readers_resolve_through_the_recorded_team_info():
    topics = team_topics(ROBOTS, MOCAP + DRIVER, simulator=False)
    info = team_info(1, 'default', [], ROBOTS, [1.0, 1.0], [0.0, 0.0], 'realtime', False,
                     10.0, topics, MOCAP + DRIVER)
    assert info['remaps'] == MOCAP + DRIVER
    names = topic_names(info, 'follower_2')
    assert names['pose'] == '/mocap/follower_2/pose'
    assert names['wheel_voltages'] == '/follower_2/base/commands'
    assert names['controller_state'] == '/follower_2/controller_state'
    # a bag with only the remap texts (no topics) resolves the same way
    assert topic_names({'remaps': MOCAP + DRIVER}, 'follower_2') == \
        {**names, 'ground_truth': '/follower_2/ground_truth'}
    # the command line's flags still win over the bag
    assert topic_names(info, 'follower_2', pose_topics={'follower_2': '/other'})['pose'] == \
        '/other'
    # a bag without team topics: the contract names
    assert topic_names({}, 'follower_1')['pose'] == '/follower_1/pose'


def _odometry_bag(path, stamps_ns, poses):
    """Write a bag as the recorder does for a remapped follower with pose_type Odometry."""
    from wmr_formation_ros.core.geometry import yaw_to_quaternion
    from wmr_formation_ros.records.bag import BagWriter
    remaps = ['follower_1:pose:=/odom_bridge/follower_1']
    info = team_info(1, 'default', [], ['follower_1'], [1.0], [0.0], 'realtime', False, 1.0,
                     team_topics(['follower_1'], remaps, simulator=False), remaps)
    writer = BagWriter(path, info)
    types, store, msgtype = writer.typestore.types, writer.typestore, 'nav_msgs/msg/Odometry'
    writer.add('/odom_bridge/follower_1', msgtype, {'reliable': False, 'depth': 5})
    for ns, (x, y, yaw) in zip(stamps_ns, poses):
        q = yaw_to_quaternion(yaw)
        pose = types['geometry_msgs/msg/Pose'](
            position=types['geometry_msgs/msg/Point'](x=x, y=y, z=0.0),
            orientation=types['geometry_msgs/msg/Quaternion'](*(float(c) for c in q)))
        zero = types['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)
        msg = types[msgtype](
            header=types['std_msgs/msg/Header'](
                stamp=types['builtin_interfaces/msg/Time'](sec=ns // 10 ** 9,
                                                           nanosec=ns % 10 ** 9),
                frame_id='world'), child_frame_id='base_link',
            pose=types['geometry_msgs/msg/PoseWithCovariance'](pose=pose,
                                                               covariance=np.zeros(36)),
            twist=types['geometry_msgs/msg/TwistWithCovariance'](
                twist=types['geometry_msgs/msg/Twist'](linear=zero, angular=zero),
                covariance=np.zeros(36)))
        writer.write('/odom_bridge/follower_1', ns, store.serialize_cdr(msg, msgtype))
    writer.close()


def test_a_remapped_odometry_pose_source_is_read_from_the_bag(tmp_path):
    from wmr_formation_ros.records.bag import read_series, read_tracks
    stamps = [10 ** 18 + k * 20_000_000 for k in range(5)]
    poses = [(0.1 * k, -0.2 * k, 0.05 * k) for k in range(5)]
    _odometry_bag(tmp_path / 'bag', stamps, poses)
    series, _info = read_series(tmp_path / 'bag')
    assert series['stamp_ns'].tolist() == stamps
    assert np.allclose(series['pose_measured'][:, 0], poses, atol=1e-12)
    track = read_tracks([tmp_path / 'bag'])['tracks']['follower_1']
    assert track['topics']['pose'] == '/odom_bridge/follower_1'
    assert np.allclose(track['pose'], poses, atol=1e-12)
