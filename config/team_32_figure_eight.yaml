# 32 followers behind a figure-eight virtual leader (lemniscate of Gerono), issue #21.
# Written by wmr_formation_ros.bringup.team.write_figure_eight_team: slots on a grid behind
# the leader (rows of 4, 1.5 m apart), initial poses 1.0 m behind (along -x) their slots.
# Loaded after config/paper.yaml and config/corrections.yaml like the paper's scenarios.
/**:
  ros__parameters:
    scenario_name: team_32_figure_eight
    scenario_duration: 120.0
    robots: [follower_1, follower_2, follower_3, follower_4, follower_5, follower_6,
      follower_7, follower_8, follower_9, follower_10, follower_11, follower_12, follower_13,
      follower_14, follower_15, follower_16, follower_17, follower_18, follower_19,
      follower_20, follower_21, follower_22, follower_23, follower_24, follower_25,
      follower_26, follower_27, follower_28, follower_29, follower_30, follower_31,
      follower_32]
/virtual_leader:
  ros__parameters:
    leader:
      type: figure_eight
      center: [0.0, 0.0]
      amplitude: 15.0
      omega: 0.03
/plant_simulator:
  ros__parameters:
    initial_poses:
      follower_1: [-0.46967, -2.65165, 0.7853981633974483]
      follower_2: [-1.53033, -1.59099, 0.7853981633974483]
      follower_3: [-2.59099, -0.53033, 0.7853981633974483]
      follower_4: [-3.65165, 0.53033, 0.7853981633974483]
      follower_5: [-1.53033, -3.712311, 0.7853981633974483]
      follower_6: [-2.59099, -2.65165, 0.7853981633974483]
      follower_7: [-3.65165, -1.59099, 0.7853981633974483]
      follower_8: [-4.712311, -0.53033, 0.7853981633974483]
      follower_9: [-2.59099, -4.772971, 0.7853981633974483]
      follower_10: [-3.65165, -3.712311, 0.7853981633974483]
      follower_11: [-4.712311, -2.65165, 0.7853981633974483]
      follower_12: [-5.772971, -1.59099, 0.7853981633974483]
      follower_13: [-3.65165, -5.833631, 0.7853981633974483]
      follower_14: [-4.712311, -4.772971, 0.7853981633974483]
      follower_15: [-5.772971, -3.712311, 0.7853981633974483]
      follower_16: [-6.833631, -2.65165, 0.7853981633974483]
      follower_17: [-4.712311, -6.894291, 0.7853981633974483]
      follower_18: [-5.772971, -5.833631, 0.7853981633974483]
      follower_19: [-6.833631, -4.772971, 0.7853981633974483]
      follower_20: [-7.894291, -3.712311, 0.7853981633974483]
      follower_21: [-5.772971, -7.954951, 0.7853981633974483]
      follower_22: [-6.833631, -6.894291, 0.7853981633974483]
      follower_23: [-7.894291, -5.833631, 0.7853981633974483]
      follower_24: [-8.954951, -4.772971, 0.7853981633974483]
      follower_25: [-6.833631, -9.015611, 0.7853981633974483]
      follower_26: [-7.894291, -7.954951, 0.7853981633974483]
      follower_27: [-8.954951, -6.894291, 0.7853981633974483]
      follower_28: [-10.015611, -5.833631, 0.7853981633974483]
      follower_29: [-7.894291, -10.076272, 0.7853981633974483]
      follower_30: [-8.954951, -9.015611, 0.7853981633974483]
      follower_31: [-10.015611, -7.954951, 0.7853981633974483]
      follower_32: [-11.076272, -6.894291, 0.7853981633974483]
/follower_1/follower_controller:
  ros__parameters:
    formation: {rho: 2.704163456598, theta: 0.982793723247}
/follower_2/follower_controller:
  ros__parameters:
    formation: {rho: 1.677050983125, theta: 0.463647609001}
/follower_3/follower_controller:
  ros__parameters:
    formation: {rho: 1.677050983125, theta: -0.463647609001}
/follower_4/follower_controller:
  ros__parameters:
    formation: {rho: 2.704163456598, theta: -0.982793723247}
/follower_5/follower_controller:
  ros__parameters:
    formation: {rho: 3.75, theta: 0.643501108793}
/follower_6/follower_controller:
  ros__parameters:
    formation: {rho: 3.092329219213, theta: 0.244978663127}
/follower_7/follower_controller:
  ros__parameters:
    formation: {rho: 3.092329219213, theta: -0.244978663127}
/follower_8/follower_controller:
  ros__parameters:
    formation: {rho: 3.75, theta: -0.643501108793}
/follower_9/follower_controller:
  ros__parameters:
    formation: {rho: 5.031152949375, theta: 0.463647609001}
/follower_10/follower_controller:
  ros__parameters:
    formation: {rho: 4.562071897724, theta: 0.165148677415}
/follower_11/follower_controller:
  ros__parameters:
    formation: {rho: 4.562071897724, theta: -0.165148677415}
/follower_12/follower_controller:
  ros__parameters:
    formation: {rho: 5.031152949375, theta: -0.463647609001}
/follower_13/follower_controller:
  ros__parameters:
    formation: {rho: 6.408002808988, theta: 0.358770670271}
/follower_14/follower_controller:
  ros__parameters:
    formation: {rho: 6.046693311224, theta: 0.124354994547}
/follower_15/follower_controller:
  ros__parameters:
    formation: {rho: 6.046693311224, theta: -0.124354994547}
/follower_16/follower_controller:
  ros__parameters:
    formation: {rho: 6.408002808988, theta: -0.358770670271}
/follower_17/follower_controller:
  ros__parameters:
    formation: {rho: 7.830229881683, theta: 0.291456794478}
/follower_18/follower_controller:
  ros__parameters:
    formation: {rho: 7.537406715841, theta: 0.099668652491}
/follower_19/follower_controller:
  ros__parameters:
    formation: {rho: 7.537406715841, theta: -0.099668652491}
/follower_20/follower_controller:
  ros__parameters:
    formation: {rho: 7.830229881683, theta: -0.291456794478}
/follower_21/follower_controller:
  ros__parameters:
    formation: {rho: 9.27698765764, theta: 0.244978663127}
/follower_22/follower_controller:
  ros__parameters:
    formation: {rho: 9.031195934094, theta: 0.083141231888}
/follower_23/follower_controller:
  ros__parameters:
    formation: {rho: 9.031195934094, theta: -0.083141231888}
/follower_24/follower_controller:
  ros__parameters:
    formation: {rho: 9.27698765764, theta: -0.244978663127}
/follower_25/follower_controller:
  ros__parameters:
    formation: {rho: 10.738365797457, theta: 0.211093333223}
/follower_26/follower_controller:
  ros__parameters:
    formation: {rho: 10.526751635714, theta: 0.071307464785}
/follower_27/follower_controller:
  ros__parameters:
    formation: {rho: 10.526751635714, theta: -0.071307464785}
/follower_28/follower_controller:
  ros__parameters:
    formation: {rho: 10.738365797457, theta: -0.211093333223}
/follower_29/follower_controller:
  ros__parameters:
    formation: {rho: 12.209115447075, theta: 0.185347949996}
/follower_30/follower_controller:
  ros__parameters:
    formation: {rho: 12.023414656411, theta: 0.062418809996}
/follower_31/follower_controller:
  ros__parameters:
    formation: {rho: 12.023414656411, theta: -0.062418809996}
/follower_32/follower_controller:
  ros__parameters:
    formation: {rho: 12.209115447075, theta: -0.185347949996}
