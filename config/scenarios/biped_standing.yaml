name: biped_standing
description: >
  A 12-dof biped (robots/biped.urdf, 30 kg, floating base `pelvis`) stands on the floor
  (environment/floor.urdf: a 6 x 6 m slab whose top face is z = 0 of its link frame, mounted at
  the world origin). Each sole is the bottom face of its foot box, 0.05 m below the ankle axis:
  as a contract surface, position (0, 0, -0.05) in the foot link frame with quaternion
  [1, 0, 0, 0] (pi about x), so that its normal points down out of the sole; its rectangle is
  0.22 x 0.12 m. The floor's top face (normal +z, 6 x 6 m) is declared twice, floor_left and
  floor_right, because a posture uses each surface at most once: contact L puts the left sole
  on floor_left, R the right sole on floor_right. With all joints at zero the pelvis stands 0.90 m
  above flat soles (the base guess) and the centre of mass is at z = 0.77 m midway between the
  feet (y = 0, soles at y = +-0.1), inside the support polygon of two feet: [L, R] is statically
  easy. On one foot ([L]) the centre of mass must be brought over that sole (|y - 0.1| <= 0.06),
  which needs the hips to roll the body over the stance leg. No object goal: the cost is the
  torques (and the generator's small regularisation).
entities:
  biped:
    kind: floating_robot
    model: robots/biped.urdf
    base: {position: [0.0, 0.0, 0.9], quaternion: [0.0, 0.0, 0.0, 1.0]}
  floor:
    kind: environment
    model: environment/floor.urdf
    base: {position: [0.0, 0.0, 0.0], quaternion: [0.0, 0.0, 0.0, 1.0]}
surfaces:
  left_sole:
    entity: biped
    link: left_foot
    placement: {position: [0.0, 0.0, -0.05], quaternion: [1.0, 0.0, 0.0, 0.0]}
    half_extents: [0.11, 0.06]
    mu: 0.8
  right_sole:
    entity: biped
    link: right_foot
    placement: {position: [0.0, 0.0, -0.05], quaternion: [1.0, 0.0, 0.0, 0.0]}
    half_extents: [0.11, 0.06]
    mu: 0.8
  floor_left:
    entity: floor
    link: floor
    placement: {position: [0.0, 0.0, 0.0], quaternion: [0.0, 0.0, 0.0, 1.0]}
    half_extents: [3.0, 3.0]
    mu: 0.8
  floor_right:
    entity: floor
    link: floor
    placement: {position: [0.0, 0.0, 0.0], quaternion: [0.0, 0.0, 0.0, 1.0]}
    half_extents: [3.0, 3.0]
    mu: 0.8
contacts:
  L: {surfaces: [left_sole, floor_left]}
  R: {surfaces: [right_sole, floor_right]}
collision:
  margin: 0.01
initial_posture: [L, R]
final_posture: [L, R]
weights: {object_distance: 0.0, torque: 1.0e-4}
