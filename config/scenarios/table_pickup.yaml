name: table_pickup
description: >
  The stick lies on a table in front of the left arm of one platform (the thesis's two KUKA iiwa
  14 arms, 1.6 m apart). The left arm picks it up from above with its suction pad (C1, left half
  of the stick's top face), hands it to the right arm (C2, right half), and the right arm brings
  it in front of itself. The stick rests on the table by friction alone (C0: its bottom face on
  the table top, no adhesion), at the place initial_locations gives (where the stick's base pose puts it). The right arm cannot reach
  the table (its shoulder is 1.45 m from the stick's right half, its pad at most 0.97 m), and the
  goal is out of the left arm's reach, so the route is {C0} -> {C0,C1} -> {C1} -> {C1,C2} -> {C2}.
entities:
  platform:                    # on a 0.35 m pedestal; left arm at y = 0.8, right arm at y = -0.8
    kind: fixed_robot
    model: robots/iiwa_platform.urdf
    base: {position: [0.0, 0.0, 0.35], quaternion: [0.0, 0.0, 0.0, 1.0]}
    initial_joints: {left_a2: 0.3, left_a4: -1.7, left_a6: 1.14, right_a2: 0.3, right_a4: -1.7, right_a6: 1.14}
  table:                       # top face 0.8 x 0.8 m at z = 0.75, centred at (0.75, 0.7)
    kind: environment
    model: environment/table.urdf
    base: {position: [0.75, 0.7, 0.0], quaternion: [0.0, 0.0, 0.0, 1.0]}
  stick:                       # lying on the table along y, its half a towards +y
    kind: object
    model: objects/stick.urdf
    base: {position: [0.5, 0.7, 0.775], quaternion: [0.0, 0.0, -0.7071068, 0.7071068]}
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
  stick_bottom:                # the middle 0.6 m of the bottom face, normal down (-z)
    entity: stick
    link: stick
    placement: {position: [0.0, 0.0, -0.025], quaternion: [1.0, 0.0, 0.0, 0.0]}
    half_extents: [0.3, 0.02]
    mu: 0.5
  table_top:
    entity: table
    link: table
    placement: {position: [0.0, 0.0, 0.75], quaternion: [0.0, 0.0, 0.0, 1.0]}
    half_extents: [0.4, 0.4]
    mu: 0.5
contacts:
  C0: {surfaces: [stick_bottom, table_top]}     # the stick on the table, friction only
  C1: {surfaces: [left_pad, stick_top_a]}       # left arm
  C2: {surfaces: [right_pad, stick_top_b]}      # right arm
collision:
  margin: 0.01
initial_posture: [C0]
initial_locations:             # the stick's centre 0.25 m from the table's, along the table's y
  C0: {x: -0.25, y: 0.0, theta: -1.5707963}
final_posture: [C2]
goal:
  object: stick
  position: [0.5, -0.8, 0.8]
  tolerance: 0.15
weights: {object_distance: 100.0, torque: 1.0e-5}
