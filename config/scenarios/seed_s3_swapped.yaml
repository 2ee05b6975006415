name: seed_s3_swapped
description: >
  Thesis scenario 3. The platforms of scenario 2 swapped: platform 2 stands where platform 1
  stood and platform 1 beyond it. Row from +y to -y: platform 2 left (y = 0.8), platform 2 right
  (-0.8), platform 1 left (-2.4), platform 1 right (-4.0). The arm of C1 (platform 1 left) and the
  arm of C4 (platform 2 right) now face each other across the 1.6 m gap, so the planner hands over
  directly: {C1} -> {C1,C4} -> {C4}.
  Geometry: every arm faces +x and all four stand in one row along y, 1.6 m apart (within a
  platform and across the gap between the platforms alike). Two arms can hold the 1 m stick
  together only if their bases are at most about 2.9 m apart (0.97 m from shoulder to pad face
  for each arm, at most 0.96 m between the two pads on the stick), so only neighbours in the row
  can hand it over: two arms 3.2 m apart never reach the stick together. The stick rests on the
  suction pads on the two halves of its top face (stick_top_a, stick_top_b); C1 and C3 use half a,
  C2 and C4 half b, so the hand-overs C1-C2, C2-C3 and C3-C4 each use both halves.
  The goal puts the stick's centre in front of the arm of C4, where no pair of arms holding it
  together can bring it (the other arm would have to reach 1.1 m sideways), so the goal is met
  only when the C4 arm holds it alone.
entities:
  platform1:                   # left arm at y = -2.4, right arm at y = -4.0
    kind: fixed_robot
    model: robots/iiwa_platform.urdf
    base: {position: [0.0, -3.2, 0.0], quaternion: [0.0, 0.0, 0.0, 1.0]}
    initial_joints: {left_a2: 0.3, left_a4: -1.7, left_a6: 1.14, right_a2: 0.3, right_a4: -1.7, right_a6: 1.14}
  platform2:                   # left arm at y = 0.8, right arm at y = -0.8
    kind: fixed_robot
    model: robots/iiwa_platform.urdf
    base: {position: [0.0, 0.0, 0.0], quaternion: [0.0, 0.0, 0.0, 1.0]}
    initial_joints: {left_a2: 0.3, left_a4: -1.7, left_a6: 1.14, right_a2: 0.3, right_a4: -1.7, right_a6: 1.14}
  stick:
    kind: object
    model: objects/stick.urdf
    base: {position: [0.5, -2.65, 0.42], quaternion: [0.0, 0.0, -0.7071068, 0.7071068]}
  floor:
    kind: environment
    model: environment/floor.urdf
    base: {position: [0.0, 0.0, 0.0], quaternion: [0.0, 0.0, 0.0, 1.0]}
surfaces:
  platform1_left_pad:
    entity: platform1
    link: left_pad
    placement: {position: [0.0, 0.0, 0.02], quaternion: [0.0, 0.0, 0.0, 1.0]}
    half_extents: [0.02, 0.02]
    mu: 0.8
    adhesion: 300.0
  platform1_right_pad:
    entity: platform1
    link: right_pad
    placement: {position: [0.0, 0.0, 0.02], quaternion: [0.0, 0.0, 0.0, 1.0]}
    half_extents: [0.02, 0.02]
    mu: 0.8
    adhesion: 300.0
  platform2_left_pad:
    entity: platform2
    link: left_pad
    placement: {position: [0.0, 0.0, 0.02], quaternion: [0.0, 0.0, 0.0, 1.0]}
    half_extents: [0.02, 0.02]
    mu: 0.8
    adhesion: 300.0
  platform2_right_pad:
    entity: platform2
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
  C1: {surfaces: [platform1_left_pad, stick_top_a]}    # platform 1, left arm
  C2: {surfaces: [platform1_right_pad, stick_top_b]}   # platform 1, right arm
  C3: {surfaces: [platform2_left_pad, stick_top_a]}    # platform 2, left arm
  C4: {surfaces: [platform2_right_pad, stick_top_b]}   # platform 2, right arm
collision:
  margin: 0.01
initial_posture: [C1]
final_posture: [C4]
goal:
  object: stick
  position: [0.5, -0.8, 0.45]
  tolerance: 0.15
weights: {object_distance: 100.0, torque: 1.0e-5}
