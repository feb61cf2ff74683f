# The joints a real cell's drivers take, in the exported trajectory's order, and the limits
# every export is checked against (mgdrake/planning/driver_joints.py; the format is
# docs/TRAJECTORY_FORMAT.md). Schema: mgdrake.planning.driver_joints.DriverJointsConfig.
#
# model_joints: the joints of this project's model (models/shadow_hand_ur10e/urdf) that the
# driver joint moves: the actuated one first, then the joints coupled to it (URDF <mimic>);
# the driver joint's value is their sum.
sources:
  ur10e: >-
    Names: the Universal Robots ROS 2 driver's (ur_robot_driver). Ranges and maximum joint
    speeds: the UR10e technical specification (every joint +-360 deg, the elbow used within
    +-180 deg; 120 deg/s base and shoulder, 180 deg/s elbow and wrists). The specification
    gives no joint acceleration limit: 5.0 rad/s^2 is this project's choice, above the 3.0
    the reach is timed with (mgdrake/pipeline/reach.py) and the 3.14 that the lift's
    minimum-jerk rise (0.2 m in 1 s) commanded at wrist_1 on the default run; a lift that
    would pass 98 % of a joint's speed or acceleration limit here is slowed before it runs
    (systems/lift_episode.py: ArmLiftWithinLimits). Set it to your cell's own safety
    configuration.
  shadow_hand: >-
    Names: the Shadow Robot ROS driver's (prefix rh_; J1 the distal joint; FFJ0, MFJ0, RFJ0
    and LFJ0 the coupled distal pair J1 + J2, which the driver commands as one joint).
    Ranges: the Shadow Dexterous Hand model this project simulates (the OpenAI MJCF's, as in
    models/shadow_hand_ur10e/urdf/shadow_hand_right.urdf); the coupled pair's range is the
    sum of its two joints' ranges. No hand joint speed is checked (the model gives none).
arm:
- {name: shoulder_pan_joint, model_joints: [shoulder_pan_joint], lower: -6.2832, upper: 6.2832, max_velocity: 2.0944, max_acceleration: 5.0}
- {name: shoulder_lift_joint, model_joints: [shoulder_lift_joint], lower: -6.2832, upper: 6.2832, max_velocity: 2.0944, max_acceleration: 5.0}
- {name: elbow_joint, model_joints: [elbow_joint], lower: -3.1416, upper: 3.1416, max_velocity: 3.1416, max_acceleration: 5.0}
- {name: wrist_1_joint, model_joints: [wrist_1_joint], lower: -6.2832, upper: 6.2832, max_velocity: 3.1416, max_acceleration: 5.0}
- {name: wrist_2_joint, model_joints: [wrist_2_joint], lower: -6.2832, upper: 6.2832, max_velocity: 3.1416, max_acceleration: 5.0}
- {name: wrist_3_joint, model_joints: [wrist_3_joint], lower: -6.2832, upper: 6.2832, max_velocity: 3.1416, max_acceleration: 5.0}
hand:
- {name: rh_WRJ2, model_joints: [WRJ1], lower: -0.489, upper: 0.14}
- {name: rh_WRJ1, model_joints: [WRJ0], lower: -0.698, upper: 0.489}
- {name: rh_FFJ4, model_joints: [FFJ3], lower: -0.349, upper: 0.349}
- {name: rh_FFJ3, model_joints: [FFJ2], lower: 0.0, upper: 1.571}
- {name: rh_FFJ0, model_joints: [FFJ1, FFJ0], lower: 0.0, upper: 3.142}
- {name: rh_MFJ4, model_joints: [MFJ3], lower: -0.349, upper: 0.349}
- {name: rh_MFJ3, model_joints: [MFJ2], lower: 0.0, upper: 1.571}
- {name: rh_MFJ0, model_joints: [MFJ1, MFJ0], lower: 0.0, upper: 3.142}
- {name: rh_RFJ4, model_joints: [RFJ3], lower: -0.349, upper: 0.349}
- {name: rh_RFJ3, model_joints: [RFJ2], lower: 0.0, upper: 1.571}
- {name: rh_RFJ0, model_joints: [RFJ1, RFJ0], lower: 0.0, upper: 3.142}
- {name: rh_LFJ5, model_joints: [LFJ4], lower: 0.0, upper: 0.785}
- {name: rh_LFJ4, model_joints: [LFJ3], lower: -0.349, upper: 0.349}
- {name: rh_LFJ3, model_joints: [LFJ2], lower: 0.0, upper: 1.571}
- {name: rh_LFJ0, model_joints: [LFJ1, LFJ0], lower: 0.0, upper: 3.142}
- {name: rh_THJ5, model_joints: [THJ4], lower: -1.047, upper: 1.047}
- {name: rh_THJ4, model_joints: [THJ3], lower: 0.0, upper: 1.222}
- {name: rh_THJ3, model_joints: [THJ2], lower: -0.209, upper: 0.209}
- {name: rh_THJ2, model_joints: [THJ1], lower: -0.524, upper: 0.524}
- {name: rh_THJ1, model_joints: [THJ0], lower: -1.571, upper: 0.0}
