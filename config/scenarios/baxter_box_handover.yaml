name: baxter_box_handover
description: >
  Rethink Robotics' Baxter (example-robot-data 6.0.0's baxter.urdf, the robot of
  HPP-manipulation's published benchmarks), fixed on its pedestal with its root link at 0.926 m as
  in those benchmarks, hands a 0.5 kg box (objects/box.urdf, 0.3 x 0.1 x 0.1 m) over from its
  right gripper to its left one. Its head and the fingers of both electric grippers are locked
  (locked_joints; the fingers open by 2 cm each, as the benchmarks lock them), so the 14 arm
  joints are the variables, and the pairs its SRDF (baxter_manipulation.srdf) disables are never
  checked: without them 16 pairs overlap with all joints at zero, by up to 10 cm (the arm
  cylinders and their neighbours two joints away, the torso mesh against the shoulders). Each
  gripper is a 4 x 4 cm contact patch 6 mm beyond its fingertips (surface on the `*_gripper`
  frame, whose rigid body holds the locked fingers); a grasp holds 100 N (the contact's adhesion).
  The box lies on a table in front of the right arm (C0: bottom face on the table top at the place
  initial_locations gives); the right gripper takes it from above (C1, top face), the left one
  from below (C2, bottom face) once it is lifted, and the left arm alone brings it within 0.05 m
  of (0.45, 0.9, 1.0), on Baxter's left (final_match exact: the right gripper has let go; the
  right arm alone gets within 0.04 m of that point, but the task is to end in the left gripper).
  The left gripper can hold the box only by its bottom face, which lies on the table until the
  right gripper lifts the box, so the route is {C0} -> {C0,C1} -> {C1} -> {C1,C2} -> {C2}.
entities:
  baxter:                       # the pedestal's foot on the floor, facing +x
    kind: fixed_robot
    model: example-robot-data/robots/baxter_description/urdf/baxter.urdf
    srdf: example-robot-data/robots/baxter_description/srdf/baxter_manipulation.srdf
    base: {position: [0.0, 0.0, 0.926], quaternion: [0.0, 0.0, 0.0, 1.0]}
    locked_joints: {head_pan: 0.0, l_gripper_l_finger_joint: 0.02, l_gripper_r_finger_joint: -0.02,
                    r_gripper_l_finger_joint: 0.02, r_gripper_r_finger_joint: -0.02}
    initial_joints: {right_s1: -0.5, right_e1: 1.5, right_w1: 0.6, left_s1: -0.5, left_e1: 1.5, left_w1: 0.6}
  table:                        # top face 0.8 x 0.8 m at z = 0.75
    kind: environment
    model: environment/table.urdf
    base: {position: [0.85, 0.0, 0.0], quaternion: [0.0, 0.0, 0.0, 1.0]}
  box:
    kind: object
    model: objects/box.urdf
    base: {position: [0.7, -0.3, 0.8], quaternion: [0.0, 0.0, 0.0, 1.0]}
surfaces:
  right_grip:                   # between the open fingertips, normal along the gripper's z
    entity: baxter
    link: right_gripper
    placement: {position: [0.0, 0.0, 0.006], quaternion: [0.0, 0.0, 0.0, 1.0]}
    half_extents: [0.02, 0.02]
    mu: 0.8
  left_grip:
    entity: baxter
    link: left_gripper
    placement: {position: [0.0, 0.0, 0.006], quaternion: [0.0, 0.0, 0.0, 1.0]}
    half_extents: [0.02, 0.02]
    mu: 0.8
  table_top:
    entity: table
    link: table
    placement: {position: [0.0, 0.0, 0.75], quaternion: [0.0, 0.0, 0.0, 1.0]}
    half_extents: [0.4, 0.4]
    mu: 0.5
  box_top:
    entity: box
    link: box
    placement: {position: [0.0, 0.0, 0.05], quaternion: [0.0, 0.0, 0.0, 1.0]}
    half_extents: [0.15, 0.05]
    mu: 0.8
  box_bottom:
    entity: box
    link: box
    placement: {position: [0.0, 0.0, -0.05], quaternion: [1.0, 0.0, 0.0, 0.0]}
    half_extents: [0.15, 0.05]
    mu: 0.8
contacts:
  C0: {surfaces: [box_bottom, table_top]}                     # the box on the table
  C1: {surfaces: [right_grip, box_top], adhesion: 100.0}       # the right gripper's grasp
  C2: {surfaces: [left_grip, box_bottom], adhesion: 100.0}     # the left gripper's grasp
collision:
  margin: 0.01
initial_posture: [C0]
initial_locations:
  C0: {x: -0.15, y: -0.3, theta: 0.0}  # the box at (0.7, -0.3), along x
final_posture: [C2]
final_match: exact
goal:
  object: box
  position: [0.45, 0.9, 1.0]
  tolerance: 0.05
weights: {object_distance: 100.0, torque: 1.0e-5}
