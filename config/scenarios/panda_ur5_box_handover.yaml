name: panda_ur5_box_handover
description: >
  Bring your own robot, from configuration only: a Franka Panda and a UR5 from example-robot-data
  6.0.0 (URDFs and collision meshes unchanged, in config/example-robot-data/; every mesh collides
  as its convex hull) hand over a box. Both stand on the floor facing +x, side by side, 1.3 m
  apart: the Panda's base at (0, +0.65, 0), the UR5's at (0, -0.65, 0). The box
  (objects/box.urdf: 0.3 x 0.1 x 0.1 m, 0.5 kg) starts held from above by the Panda's suction cup
  on its top face (C1: panda_pad on box_top) and must end carried from below by the UR5's cup on
  its bottom face (C2: ur5_pad, the tool pointing up, on box_bottom), with its centre within
  0.05 m of (0.45, -0.55, 0.45), in front of the UR5. The Panda alone gets the box no closer than
  about 0.28 m to that point (its reach ends near y = -0.3), and the box cannot float, so the
  only route is {C1} -> {C1, C2} (the hand-over at the end of the Panda's reach: the Panda holds
  the top, the UR5 comes under the bottom) -> {C2}. Top and bottom faces keep the two arms on
  opposite sides of the box, and a cup at the centre of a face holds the box without a moment.
  The cups: on the Panda a 4 x 4 cm cup between the closed fingertips (surface on panda_hand,
  0.1135 m along its z axis, 0.6 mm beyond the fingertips; the fingers are excluded from
  collision with the box, which they cannot reach past the cup's plane, and with each other,
  since closed fingertips touch by design); on the UR5 a 5 x 5 cm cup on the tool flange
  (surface on tool0, 2 mm out). Both hold 100 N by suction. The initial joint values are the
  starting guess: the Panda holding the box, hand down, 0.55 m from its base; the UR5 waiting
  below the hand-over zone with its tool up (clear of the box, so that the first posture starts
  collision-free). Tuned with the base positions moved by up to 4 cm and the goal height by
  5 cm: the plan is found in 26 of 27 such variants.
entities:
  panda:
    kind: fixed_robot
    model: example-robot-data/robots/panda_description/urdf/panda.urdf
    base: {position: [0.0, 0.65, 0.0], quaternion: [0.0, 0.0, 0.0, 1.0]}
    initial_joints: {panda_joint1: -0.614, panda_joint2: 0.674, panda_joint3: -0.543,
                     panda_joint4: -0.811, panda_joint5: 0.332, panda_joint6: 1.42,
                     panda_joint7: -1.788, panda_finger_joint1: 0.0, panda_finger_joint2: 0.0}
  ur5:
    kind: fixed_robot
    model: example-robot-data/robots/ur_description/urdf/ur5_robot.urdf
    base: {position: [0.0, -0.65, 0.0], quaternion: [0.0, 0.0, 0.0, 1.0]}
    initial_joints: {shoulder_pan_joint: 0.613, shoulder_lift_joint: -0.864, elbow_joint: 1.723,
                     wrist_1_joint: -2.429, wrist_2_joint: 1.571, wrist_3_joint: -0.613}
  box:
    kind: object
    model: objects/box.urdf
    base: {position: [0.45, 0.1, 0.4], quaternion: [0.0, 0.0, -0.7071068, 0.7071068]}
  floor:
    kind: environment
    model: environment/floor.urdf
    base: {position: [0.0, 0.0, 0.0], quaternion: [0.0, 0.0, 0.0, 1.0]}
surfaces:
  panda_pad:                        # suction cup between the Panda's closed fingertips
    entity: panda
    link: panda_hand
    placement: {position: [0.0, 0.0, 0.1135], quaternion: [0.0, 0.0, 0.0, 1.0]}
    half_extents: [0.02, 0.02]
    mu: 0.8
    adhesion: 100.0
  ur5_pad:                          # suction cup on the UR5's tool flange
    entity: ur5
    link: tool0
    placement: {position: [0.0, 0.0, 0.002], quaternion: [0.0, 0.0, 0.0, 1.0]}
    half_extents: [0.025, 0.025]
    mu: 0.8
    adhesion: 100.0
  box_top:                          # the top face z = +0.05 (normal +z of the box)
    entity: box
    link: box
    placement: {position: [0.0, 0.0, 0.05], quaternion: [0.0, 0.0, 0.0, 1.0]}
    half_extents: [0.15, 0.05]
    mu: 0.8
  box_bottom:                       # the bottom face z = -0.05 (pi about x: normal -z)
    entity: box
    link: box
    placement: {position: [0.0, 0.0, -0.05], quaternion: [1.0, 0.0, 0.0, 0.0]}
    half_extents: [0.15, 0.05]
    mu: 0.8
contacts:
  C1: {surfaces: [panda_pad, box_top]}
  C2: {surfaces: [ur5_pad, box_bottom]}
collision:
  margin: 0.01
  exclude:
    - [panda/panda_leftfinger, box/box]
    - [panda/panda_rightfinger, box/box]
    - [panda/panda_leftfinger, panda/panda_rightfinger]
initial_posture: [C1]
final_posture: [C2]
goal:
  object: box
  position: [0.45, -0.55, 0.45]
  tolerance: 0.05
weights: {object_distance: 100.0, torque: 1.0e-5}
