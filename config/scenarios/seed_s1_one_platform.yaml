name: seed_s1_one_platform
description: >
  Thesis scenario 1. One platform (two KUKA iiwa 14 arms 1.6 m apart on one base, facing +x)
  holds a 1 m stick with suction pads. The stick starts on the left arm's pad (C1, left half of its
  top face) and must end on the right arm's pad (C2, right half of its top face), with the stick
  brought in front of the right arm. One arm alone cannot hand the stick over, and the stick cannot
  float: the only route is {C1} -> {C1, C2} -> {C2}.
entities:
  platform:
    kind: fixed_robot
    model: robots/iiwa_platform.urdf
    base: {position: [0.0, 0.0, 0.0], quaternion: [0.0, 0.0, 0.0, 1.0]}
    initial_joints: {left_a2: 0.3, left_a4: -1.7, left_a6: 1.14, right_a2: 0.3, right_a4: -1.7, right_a6: 1.14}
  stick:
    kind: object
    model: objects/stick.urdf
    base: {position: [0.5, 0.55, 0.42], quaternion: [0.0, 0.0, -0.7071068, 0.7071068]}
  floor:
    kind: environment
    model: environment/floor.urdf
    base: {position: [0.0, 0.0, 0.0], quaternion: [0.0, 0.0, 0.0, 1.0]}
surfaces:
  left_pad:
    entity: platform
    link: left_pad
    placement: {position: [0.0, 0.0, 0.02], quaternion: [0.0, 0.0, 0.0, 1.0]}
    half_extents: [0.02, 0.02]
    mu: 0.8
    adhesion: 300.0
  right_pad:
    entity: platform
    link: right_pad
    placement: {position: [0.0, 0.0, 0.02], quaternion: [0.0, 0.0, 0.0, 1.0]}
    half_extents: [0.02, 0.02]
    mu: 0.8
    adhesion: 300.0
  stick_top_a:
    entity: stick
    link: stick
    placement: {position: [-0.25, 0.0, 0.025], quaternion: [0.0, 0.0, 0.0, 1.0]}
    half_extents: [0.25, 0.025]
    mu: 0.8
  stick_top_b:
    entity: stick
    link: stick
    placement: {position: [0.25, 0.0, 0.025], quaternion: [0.0, 0.0, 0.0, 1.0]}
    half_extents: [0.25, 0.025]
    mu: 0.8
contacts:
  C1: {surfaces: [left_pad, stick_top_a]}
  C2: {surfaces: [right_pad, stick_top_b]}
collision:
  margin: 0.01
initial_posture: [C1]
final_posture: [C2]
goal:
  object: stick
  position: [0.5, -0.8, 0.45]
  tolerance: 0.15
weights: {object_distance: 100.0, torque: 1.0e-5}
