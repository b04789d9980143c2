mecano: 1
title: Heavy top held by a spherical joint (node at the centre of mass)
# The top of heavy_top.yaml modelled the other way: the rigid body's node sits at the
# centre of mass (0, 1, 0) and a spherical joint ties the point (0, 0, 0) of the body to
# the ground. The initial velocity of the centre of mass follows from the spin:
# v = Omega x c = (0, 150, -60/13) x (0, 1, 0) = (60/13, 0, 0).
# Index-3 constraints need a dissipative integrator: generalized-alpha (rho_inf = 0.9).
# It is about 12 times more accurate than the node-at-the-pivot model at equal step
# (docs/theory.md, Joints); h = 0.001 gives a centre-of-mass error of ~5e-3 at t = 0.5.

nodes:
  com: [0, 1, 0]

rigid_bodies:
  disk:
    node: com
    mass: 15
    inertia: [0.234375, 0.46875, 0.234375]   # about the centre of mass, body axes

joints:
  pivot: {type: spherical, nodes: [ground, com], point: [0, 0, 0]}

initial:
  com: {velocity: [4.615384615384615, 0, 0], angular_velocity: [0, 150, -4.615384615384615], frame: body}

loads:
  - {gravity: [0, 0, -9.81]}

analysis:
  type: dynamic
  end: 1.0
  step: 0.001
  integrator: {scheme: generalized-alpha, rho_inf: 0.9}

output:
  file: heavy_top_joint.h5
