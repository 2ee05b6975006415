name: talos_one_step
description: >
  Talos (PAL Robotics; example-robot-data 6.0.0's talos_reduced_box.urdf, its collision meshes as
  convex hulls, 90 kg, 32 joints) with the head and both grippers locked (locked_joints: 28 joints
  are variables, plus the 6 of the floating base) and the pairs its SRDF disables never checked
  (without them, 9 pairs are closer than the 1 cm margin in half_sitting: the hip meshes overlap
  by 9 cm). It stands in the SRDF's half_sitting with its soles (the feet's collision boxes,
  friction 0.8, no adhesion) on the floor at (0, +-0.085), where initial_locations puts them.
  Every posture balances the floating base: the foot forces carry the weight, which the free
  flyer's six torque rows being zero expresses. Its floating base must end within 0.05 m of (0.35,
  0.0, 0.95), 0.35 m ahead of where it stands: a goal for the robot's own root frame (goal.object
  names the floating robot). On both feet the base gets no further than about 0.22 m ahead (1500
  iterations of the objective phase: the centre of mass must stay over the soles), so Talos steps:
  it shifts its weight onto the left foot and lifts the right one ({L}), then puts it down ahead
  (R2: the right sole on the floor again, its location a variable of the posture) and brings the
  base over both feet: {L,R} -> {L} -> {L,R2}. R2 joins the same two surfaces as R; a posture uses
  a surface once, so R and R2 never coexist, and since the search never re-enters a visited
  contact set, the step has to be a contact of its own: {L,R2} is new where {L,R} would be a
  return. The objective phase gets 300 iterations (solver_options; today's default): the step moves a foot
  by about 0.5 m, and with the former default 60 (SR1 steps) the plan ended short of the goal in 2 of 12 plans whose goal was
  moved by micrometres (none of 12 with 300; with the goal 0.4 m ahead, 2 of 20 even with 300).
  bench/bench_robots.py measures this.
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
contacts:
  L: {surfaces: [left_sole, floor_left]}
  R: {surfaces: [right_sole, floor_right]}
  R2: {surfaces: [right_sole, floor_right]}                   # the right foot, after the step
collision:
  margin: 0.01
initial_posture: [L, R]
initial_locations:
  L: {x: 0.0, y: 0.085, theta: 0.0}
  R: {x: 0.0, y: -0.085, theta: 0.0}
final_posture: [L, R2]
goal:
  object: talos
  position: [0.35, 0.0, 0.95]
  tolerance: 0.05
weights: {object_distance: 100.0, torque: 1.0e-5}
solver_options: {optimization_iterations: 300, hessian: limited-memory}
# Postures only unless a request asks for motions: the motion planner leaves a foot or a hand
# first and shifts the weight after, so its motions for a floating base are refused as not
# statically stable (README, "Humanoids and dual-arm robots").
motions: false
