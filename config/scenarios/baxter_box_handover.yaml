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
  gripper is a 4 x 4 cm contact patch just beyond its fingertips (surface on the `*_gripper`
  frame, whose rigid body holds the locked fingers; 0.5 mm beyond the right gripper's rounded
  tips, 0.8 mm beyond the left one's flat tips, so that a released box is clear of the fingers); a
  grasp holds 100 N (the contact's adhesion). The box lies on a table in front of the right arm
  (C0: bottom face on the table top at the place initial_locations gives); the right gripper takes
  it from above (C1, top face), the left one from below (C2, bottom face) once it is lifted, and
  the left arm alone brings it within 0.05 m of (0.45, 0.9, 1.0), on Baxter's left (final_match
  exact: the right gripper has let go; the right arm alone gets within 0.04 m of that point, but
  the task is to end in the left gripper). The left gripper can hold the box only by its bottom
  face, which lies on the table until the right gripper lifts the box, so the route is {C0} ->
  {C0,C1} -> {C1} -> {C1,C2} -> {C2}. The starting guess has the right gripper over the box and
  the left one waiting under the hand-over zone, pointing up, and the goal's weight is 30 (not
  100): the hand-over is the fragile posture (the left wrist at its joint limit to point the
  gripper up, the right arm stretched), and a weaker pull keeps the posture before it less
  stretched. With both arms folded as the guess, 3 of 20 plans whose goal was moved by micrometres
  ended short of the goal; with this guess and weight 100, 4 of 20 plans run after another
  scenario's plan in the same process; as written, none of 80 and none of 40. Moving the table or
  the goal by 3 cm, 6 of 8 variants reach the goal (bench/bench_robots.py measures these).
entities:
  baxter:                       # the pedestal's foot on the floor, facing +x
    kind: fixed_robot
    model: example-robot-data/robots/baxter_description/urdf/baxter.urdf
    srdf: example-robot-data/robots/baxter_description/srdf/baxter_manipulation.srdf
    base: {position: [0.0, 0.0, 0.926], quaternion: [0.0, 0.0, 0.0, 1.0]}
    locked_joints: {head_pan: 0.0, l_gripper_l_finger_joint: 0.02, l_gripper_r_finger_joint: -0.02,
                    r_gripper_l_finger_joint: 0.02, r_gripper_r_finger_joint: -0.02}
    initial_joints:             # the right gripper over the box, the left one waiting under
      {right_s0: 0.751, right_s1: -0.916, right_e0: -0.045, right_e1: 1.936, right_w0: 0.052,
       right_w1: 0.552, right_w2: 0.953,                  # the hand-over zone, pointing up
       left_s0: 0.909, left_s1: -0.265, left_e0: -0.915, left_e1: 0.706, left_w0: 0.03,
       left_w1: 2.094, left_w2: 0.19}
  table:                        # top face 0.8 x 0.8 m at z = 0.75
    kind: environment
    model: environment/table.urdf
    base: {position: [0.85, 0.0, 0.0], quaternion: [0.0, 0.0, 0.0, 1.0]}
  box:
    kind: object
    model: objects/box.urdf
    base: {position: [0.7, -0.3, 0.8], quaternion: [0.0, 0.0, 0.0, 1.0]}
surfaces:
  right_grip:                   # between the open fingertips, normal along the gripper's z,
    entity: baxter              # 0.5 mm beyond the rounded tips (the left hand's are flat)
    link: right_gripper
    placement: {position: [0.0, 0.0, 0.012], quaternion: [0.0, 0.0, 0.0, 1.0]}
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
weights: {object_distance: 30.0, torque: 1.0e-5}
# Postures only unless a request asks for motions: with motions, the motions into the hand-over
# {C1} -> {C1,C2} are refused (the box in one gripper is not statically stable a few percent of
# the way from {C1}) and the plan ends no_plan (README, "Humanoids and dual-arm robots").
motions: false
