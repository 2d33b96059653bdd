"""
The team transport of a simulation (issue #21): its rules and messages, without DDS.

``/team/poses`` must give each follower exactly the pose its own ``PoseStamped`` gives
(lockstep = offline to round-off holds bit for bit), and reject what that rejects;
``/team/wheel_voltages`` must give each robot its own command and nothing else.
"""

import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState, MultiDOFJointState

from wmr_formation_ros.interface import contract
from wmr_formation_ros.ros.conversions import (msg_to_pose, pose_to_msg, team_pose_at,
                                               team_poses_to_msg, team_voltages_to_msg)
from wmr_formation_ros.supervision.plant_supervisor import CommandHold
from wmr_formation_ros.supervision.team_transport import (command_names, CommandBatch,
                                                          TeamCommands)

ROBOTS = ['follower_1', 'follower_2', 'follower_3']
JOINTS = ('wheel_right_joint', 'wheel_left_joint')


def test_a_team_pose_equals_the_robots_own_pose_bit_for_bit():
    rng = np.random.default_rng(3)
    msg = None
    for k in range(200):
        poses = np.column_stack([rng.uniform(-20, 20, 3), rng.uniform(-20, 20, 3),
                                 rng.uniform(-4 * math.pi, 4 * math.pi, 3)])
        stamp = 1_000_000_000 + k * 20_000_000
        before = msg
        msg = team_poses_to_msg(poses, stamp, 'world', ROBOTS, msg)
        assert before is None or msg is before   # refilled, not rebuilt
        wire = deserialize_message(serialize_message(msg), MultiDOFJointState)
        assert list(wire.joint_names) == ROBOTS
        for i in range(len(ROBOTS)):
            own = msg_to_pose(pose_to_msg(poses[i], stamp, 'world'))
            assert own[0] == stamp and wire.header.frame_id == 'world'
            np.testing.assert_array_equal(team_pose_at(wire, i), own[2])


@pytest.mark.parametrize('field, value, reason', [
    ('x', float('nan'), 'non-finite'), ('z', float('inf'), 'non-finite z'),
    ('qw', 0.5, 'quaternion')])
def test_a_bad_team_pose_is_rejected_as_a_bad_own_pose(field, value, reason):
    msg = team_poses_to_msg(np.zeros((3, 3)), 0, 'world', ROBOTS)
    transform = msg.transforms[1]
    if field == 'qw':
        transform.rotation.w = value
    else:
        setattr(transform.translation, field, value)
    with pytest.raises(ValueError, match=reason):
        team_pose_at(msg, 1)
    np.testing.assert_array_equal(team_pose_at(msg, 0), np.zeros(3))   # the others are fine


def test_a_team_pose_message_with_fewer_transforms_than_names_is_rejected():
    msg = team_poses_to_msg(np.zeros((3, 3)), 0, 'world', ROBOTS)
    msg.transforms = msg.transforms[:2]
    with pytest.raises(ValueError, match='3 names but 2 transforms'):
        team_pose_at(msg, 0)


def test_team_commands_reach_their_own_robots_only():
    names = [*command_names('follower_3', JOINTS), *command_names('follower_1', JOINTS)]
    msg = team_voltages_to_msg(names, [1.0, 2.0, -3.0, 4.0], 5_000_000_020)
    wire = deserialize_message(serialize_message(msg), JointState)
    assert wire.header.stamp.sec == 5 and wire.header.stamp.nanosec == 20
    commands, problems = TeamCommands(ROBOTS).parse(wire.name, wire.effort)
    assert problems == []
    assert commands == [(2, (1.0, 2.0)), (0, (-3.0, 4.0))]


def test_unusable_team_command_entries_are_named_and_a_known_robot_brakes():
    parse = TeamCommands(ROBOTS).parse
    commands, problems = parse(['stranger/r', 'stranger/l'], [1.0, 1.0])
    assert commands == [] and 'not a robot of the team' in problems[0]
    commands, problems = parse(['follower_2/r', 'follower_3/l'], [1.0, 1.0])
    assert commands == [(1, ())] and 'not the two wheels of one robot' in problems[0]
    commands, problems = parse(['follower_2/r', 'follower_2/l', 'follower_1/r'], [1.0] * 3)
    assert commands == [] and 'expected two of each per robot' in problems[0]
    # what the simulator does with them: the command hold's rules of a robot's own topic
    hold = CommandHold(ROBOTS, 12.0, 0.5)
    hold.u[:] = 3.0
    for i, data in parse(['follower_2/r', 'follower_2/l', 'follower_1/r', 'follower_1/l'],
                         [float('nan'), 1.0, 30.0, -1.0])[0]:
        hold.command(i, data)
    np.testing.assert_array_equal(hold.u, [[12.0, -1.0], [0.0, 0.0], [3.0, 3.0]])
    assert hold.team_warning('x', 0) is not None and hold.team_warning('x', 1) is None


def test_a_command_batch_publishes_once_per_callback_and_at_once_outside():
    batch = CommandBatch()
    batch.begin()
    assert not batch.add(('a/r', 'a/l'), (1.0, 2.0), 40)
    batch.begin()   # nested: one batch
    assert not batch.add(('b/r', 'b/l'), (3.0, 4.0), 20)
    assert not batch.close()
    assert batch.close()
    assert batch.take() == (['a/r', 'a/l', 'b/r', 'b/l'], [1.0, 2.0, 3.0, 4.0], 40)
    assert batch.take() == ([], [], None)
    batch.begin()
    assert not batch.close()   # nothing collected: nothing to publish
    assert batch.add(('a/r', 'a/l'), (0.0, 0.0), 7)   # a watchdog's zeros: publish now


def test_the_team_topics_are_in_the_contract():
    assert contract.topic_of('/team/poses') is contract.TEAM_POSES
    assert not contract.TEAM_POSES.qos.reliable   # sensor data, as a robot's own pose
    assert contract.requested(contract.TEAM_WHEEL_VOLTAGES, lockstep=True).qos.reliable
    assert contract.requested(contract.TEAM_WHEEL_VOLTAGES).accepts_any
