# ros2_control example: one follower robot takes its wheel voltages through a
# forward_command_controller (docs/hardware.md, "A ros2_control robot").
#
# Not loaded by any node of this package: it is a parameter file for a robot's own
# controller_manager (ros2_control_node), started in the robot's namespace, e.g.
#   ros2 run controller_manager ros2_control_node --ros-args -r __ns:=/follower_1 \
#       --params-file config/ros2_control_example.yaml
#   ros2 run controller_manager spawner wheel_voltage_controller -c /follower_1/controller_manager
# and the follower remapped onto the controller's input topic:
#   follower_controller --ros-args -r __ns:=/follower_1 \
#       -r wheel_voltages:=wheel_voltage_controller/commands ...
#
# The follower publishes std_msgs/Float64MultiArray data = [u_right, u_left] in volts,
# which is exactly the controller's ~/commands message; element i goes to joints[i],
# so the joint order below MUST be right wheel first, left wheel second.
/**/controller_manager:
  ros__parameters:
    update_rate: 100   # Hz; at least twice the follower's 50 Hz command rate

    wheel_voltage_controller:
      type: forward_command_controller/ForwardCommandController

    joint_state_broadcaster:
      type: joint_state_broadcaster/JointStateBroadcaster

/**/wheel_voltage_controller:
  ros__parameters:
    joints:
      - right_wheel_joint   # data[0] = u_right
      - left_wheel_joint    # data[1] = u_left
    # The command interface the hardware exports for each wheel joint.  A motor
    # driver that takes a voltage (or a PWM duty proportional to it) exports a
    # custom "voltage" interface; a driver whose only command interface is "effort"
    # may take the voltages there if its write() treats the value as volts (say so in
    # the URDF's <ros2_control> tag and never convert it to a torque).
    interface_name: voltage   # or: effort
