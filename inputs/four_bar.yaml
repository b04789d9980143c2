mecano: 1
title: Four-bar linkage driven by its crank, rigid links (kinematic check)
# Planar crank-rocker in the xy plane: ground pivots A = (0, 0) and D = (4, 0) (ground
# length 4), crank A-B of length 1 (B starts at (0, 1)), coupler B-C of length sqrt(20)
# (C starts at (4, 3)), rocker D-C of length 3. Grashof: 1 + sqrt(20) <= 3 + 4 and the
# shortest link is the crank, so the crank turns fully while the rocker swings.
#
# The links are rigid bodies (mass and inertia only matter for gravity here, which gives
# the Newton residual a force scale; the analysis is static, so the answer is pure
# kinematics: the rocker angle is Freudenstein's position solution, whatever the loads).
# Each body's reference node is one end of the link: crank at a, coupler at b, rocker at d.
#
# Joints: four parallel hinges would be 20 equations for 18 dofs (3 redundant in 3D).
# Hinge - universal - spherical - hinge is the non-redundant set: 5 + 4 + 3 + 5 = 17
# equations plus the driven crank angle = 18 = the dofs. The universal's axis_b is
# normal to the coupler in the plane, so the coupler cannot spin about B-C; the
# spherical at C then only has to keep C on the rocker.
#
# Checked by tests/verification/test_joints.py: rocker angle (hinge D) vs Freudenstein to
# 1.8e-10 rad over 36 increments, |Phi| <= 1e-10 (lengths / model size) at every step.
nodes:
  a: [0, 0, 0]
  b: [0, 1, 0]
  d: [4, 0, 0]
rigid_bodies:
  crank: {node: a, mass: 1.0, inertia: [0.1, 0.1, 0.1], center_of_mass: [0, 0.5, 0]}
  coupler: {node: b, mass: 1.0, inertia: [0.1, 0.1, 0.1], center_of_mass: [2, 1, 0]}
  rocker: {node: d, mass: 1.0, inertia: [0.1, 0.1, 0.1], center_of_mass: [0, 1.5, 0]}
joints:
  A: {type: hinge, nodes: [ground, a], axis: [0, 0, 1]}                    # at a
  B: {type: universal, nodes: [a, b], axis: [0, 0, 1], axis_b: [1, -2, 0]}  # at b
  C: {type: spherical, nodes: [b, d], point: [4, 3, 0]}
  D: {type: hinge, nodes: [ground, d], axis: [0, 0, 1]}                    # at d
functions:
  turn: {ramp: {start: 0, end: 1, from: 0, to: 1}}
motions:
  - {joint: A, angle: 6.283185307179586, function: turn}   # one turn, anticlockwise from +z
loads:
  - {gravity: [0, -9.81, 0]}
analysis:
  type: static
  steps: 36          # 10 degrees of crank per increment
output:
  file: four_bar.h5
