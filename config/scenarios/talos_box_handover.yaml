name: talos_box_handover
description: >
  Talos (PAL Robotics; example-robot-data 6.0.0's talos_reduced_box.urdf, its collision meshes as
  convex hulls, 90 kg, 32 joints) with the head and both grippers locked (locked_joints: 28 joints
  are variables, plus the 6 of the floating base) and the pairs its SRDF disables never checked
  (without them, 9 pairs are closer than the 1 cm margin in half_sitting: the hip meshes overlap
  by 9 cm). It stands in the SRDF's half_sitting with its soles (the feet's collision boxes,
  friction 0.8, no adhesion) on the floor at (0, +-0.085), where initial_locations puts them.
  Every posture balances the floating base: the foot forces (and a hand's, when it leans) carry
  the weight, which the free flyer's six torque rows being zero expresses. Its hands are 4 x 4 cm
  patches just beyond the open fingertips (the gripper's joints locked, its fingers are one rigid
  body with its palm). A 0.5 kg box (objects/box.urdf, 0.3 x 0.1 x 0.1 m) lies on a table (top at
  0.75 m, centred at (0.55, 0.55)) in front of Talos's left hand (C0: its bottom face on the table
  top, by friction, at the place initial_locations gives). Talos keeps both feet where they are
  (keep_contacts), takes the box from above with its left hand (C1: on the box's top face; a grip
  holding 100 N, the contact's adhesion), lifts it, gives it to its right hand, which takes it
  from below (C2: on the box's bottom face, 100 N), and the right hand alone brings it beside
  Talos, within 0.05 m of (0.05, -0.75, 0.85) (final_match exact: the left hand has let go). The
  right hand can hold the box only by its bottom face, which lies on the table until the left hand
  lifts the box: so the route is {C0,L,R} -> {C0,C1,L,R} -> {C1,L,R} -> {C1,C2,L,R} -> {C2,L,R}.
  Dropping the box ({L,R}) is refused at once: nothing supports it.
entities:
  talos:                        # floating base: its root link base_link hangs from a free flyer
    kind: floating_robot
    model: example-robot-data/robots/talos_data/robots/talos_reduced_box.urdf
    srdf: example-robot-data/robots/talos_data/srdf/talos.srdf
    base: {position: [0.009, 0.0, 1.01927], quaternion: [0.0, 0.0, 0.0, 1.0]}
    locked_joints: {head_1_joint: 0.0, head_2_joint: 0.0, gripper_left_joint: 0.0,
                    gripper_right_joint: 0.0}
    initial_joints:             # the SRDF's half_sitting
      {arm_left_1_joint: 0.25847, arm_left_2_joint: 0.173046, arm_left_3_joint: -0.0002,
       arm_left_4_joint: -0.525366, arm_left_7_joint: 0.1, arm_right_1_joint: -0.25847,
       arm_right_2_joint: -0.173046, arm_right_3_joint: 0.0002, arm_right_4_joint: -0.525366,
       arm_right_7_joint: 0.1, leg_left_3_joint: -0.411354, leg_left_4_joint: 0.859395,
       leg_left_5_joint: -0.448041, leg_left_6_joint: -0.001708, leg_right_3_joint: -0.411354,
       leg_right_4_joint: 0.859395, leg_right_5_joint: -0.448041, leg_right_6_joint: -0.001708,
       torso_2_joint: 0.006761}
  table:                        # top face 0.8 x 0.8 m at z = 0.75
    kind: environment
    model: environment/table.urdf
    base: {position: [0.55, 0.55, 0.0], quaternion: [0.0, 0.0, 0.0, 1.0]}
  box:
    kind: object
    model: objects/box.urdf
    base: {position: [0.4, 0.35, 0.8], quaternion: [0.0, 0.0, 0.0, 1.0]}
  floor:
    kind: environment
    model: environment/floor.urdf
    base: {position: [0.0, 0.0, 0.0], quaternion: [0.0, 0.0, 0.0, 1.0]}
surfaces:
  left_sole:                    # the bottom face of the foot box (0.21 x 0.13 m), normal down
    entity: talos
    link: leg_left_6_link
    placement: {position: [0.0, 0.0, -0.11], quaternion: [1.0, 0.0, 0.0, 0.0]}
    half_extents: [0.1, 0.06]
    mu: 0.8
  right_sole:
    entity: talos
    link: leg_right_6_link
    placement: {position: [0.0, 0.0, -0.11], quaternion: [1.0, 0.0, 0.0, 0.0]}
    half_extents: [0.1, 0.06]
    mu: 0.8
  floor_left:                   # the floor's top face, declared twice: one per foot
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
  left_hand:                    # 4 x 4 cm just beyond the open fingertips, normal along them
    entity: talos
    link: gripper_left_base_link
    placement: {position: [0.0, 0.0, -0.153], quaternion: [1.0, 0.0, 0.0, 0.0]}
    half_extents: [0.02, 0.02]
    mu: 0.8
  right_hand:
    entity: talos
    link: gripper_right_base_link
    placement: {position: [0.0, 0.0, -0.153], quaternion: [1.0, 0.0, 0.0, 0.0]}
    half_extents: [0.02, 0.02]
    mu: 0.8
  table_top:
    entity: table
    link: table
    placement: {position: [0.0, 0.0, 0.75], quaternion: [0.0, 0.0, 0.0, 1.0]}
    half_extents: [0.4, 0.4]
    mu: 0.5
  box_top:                      # the top face z = +0.05 (normal +z of the box)
    entity: box
    link: box
    placement: {position: [0.0, 0.0, 0.05], quaternion: [0.0, 0.0, 0.0, 1.0]}
    half_extents: [0.15, 0.05]
    mu: 0.8
  box_bottom:                   # the bottom face z = -0.05 (pi about x: normal -z)
    entity: box
    link: box
    placement: {position: [0.0, 0.0, -0.05], quaternion: [1.0, 0.0, 0.0, 0.0]}
    half_extents: [0.15, 0.05]
    mu: 0.8
contacts:
  L: {surfaces: [left_sole, floor_left]}
  R: {surfaces: [right_sole, floor_right]}
  C0: {surfaces: [box_bottom, table_top]}                     # the box on the table
  C1: {surfaces: [left_hand, box_top], adhesion: 100.0}       # the left hand's grip
  C2: {surfaces: [right_hand, box_bottom], adhesion: 100.0}   # the right hand's grip
collision:
  margin: 0.01
initial_posture: [L, R, C0]
initial_locations:
  L: {x: 0.0, y: 0.085, theta: 0.0}
  R: {x: 0.0, y: -0.085, theta: 0.0}
  C0: {x: -0.15, y: -0.2, theta: 0.0}  # the box at (0.4, 0.35), along x
keep_contacts: [L, R]
final_posture: [L, R, C2]
final_match: exact
goal:
  object: box
  position: [0.05, -0.75, 0.85]
  tolerance: 0.05
weights: {object_distance: 100.0, torque: 1.0e-5}
solver_options: {optimization_iterations: 60, hessian: limited-memory}
# Postures only unless a request asks for motions: the motion planner leaves a foot or a hand
# first and shifts the weight after, so its motions for a floating base are refused as not
# statically stable (README, "Humanoids and dual-arm robots").
motions: false
