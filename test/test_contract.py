"""The topic contract has one home; the rclpy profiles are the documented ones."""

from rclpy.qos import (DurabilityPolicy, qos_profile_sensor_data, QoSProfile,
                       ReliabilityPolicy)

from wmr_formation_ros.interface import contract
from wmr_formation_ros.ros import qos


def test_rclpy_profiles_follow_the_contract():
    assert qos.POSE == qos_profile_sensor_data
    assert qos.VOLTAGES == qos.GROUND_TRUTH == qos.DIAGNOSTICS == QoSProfile(depth=10)
    for profile in (qos.REFERENCE_PUB, qos.CLOCK_SUB):
        assert profile.reliability == ReliabilityPolicy.RELIABLE
        assert profile.durability == DurabilityPolicy.TRANSIENT_LOCAL and profile.depth == 10


def test_robot_topics_and_names():
    assert contract.robot_topics('r1', simulator=False) == {
        '/r1/pose': contract.POSE, '/r1/wheel_voltages': contract.WHEEL_VOLTAGES,
        '/r1/controller_state': contract.CONTROLLER_STATE}
    assert '/r1/ground_truth' in contract.robot_topics('r1')
    assert contract.pose_source(True) is contract.GROUND_TRUTH
    assert contract.topic_of('/r1/wheel_voltages') is contract.WHEEL_VOLTAGES
    assert contract.topic_of('/leader/reference').msgtype == \
        'trajectory_msgs/msg/MultiDOFJointTrajectory'
    assert contract.REFERENCE.qos.as_dict() == {'reliable': True, 'transient_local': True,
                                                'depth': 10}
