mecano: 1
title: Slider-crank with a flexible connecting rod
# A planar slider-crank in the x-y plane, modelled in 3-D (SI units: N, m, kg, s).
#
#   crank   O-A, r = 0.15 m: a rigid body carried by node O (hinged to the ground about z),
#           with node A attached to it (eliminated: it moves rigidly with the crank).
#   rod     A2-B, l = 0.30 m: a flexible steel beam, 8 elements, solid circle d = 6 mm
#           (E = 210 GPa, rho = 7850 kg/m^3: EA = 5.94e6 N, EI = 13.4 N m^2,
#           rho A = 0.222 kg/m, rod mass 0.0666 kg). First pinned-pinned bending frequency
#           (pi/l)^2 sqrt(EI / rho A) = 851 rad/s = 135 Hz.
#   slider  node S, a rigid body of 0.1 kg on a prismatic joint along global x.
#   joints  crank hinge O-ground, crank-rod hinge A-A2, rod-slider hinge B-S, slider
#           prismatic ground-S: each hinge has its own pair of nodes (two members sharing a
#           node would be welded).
#
# The crank is driven at omega = 50 pi rad/s (1500 rpm, 25 Hz: a turn every 0.04 s),
# starting at theta = 0 (crank along +x, top dead centre: slider at x = r + l = 0.45).
# Rigid kinematics: x_S = r cos(theta) + sqrt(l^2 - r^2 sin^2(theta)).
#
# The loop is planar but the rod is a flexible 3-D beam, so the hinges are not redundant
# (the rod can bend out of the plane); nothing is dropped. Two crank turns, 400 steps of
# 2e-4 s (200 per turn), generalized-alpha (index-3 constraints: not undamped Newmark).
# tests/verification/test_mechanisms.py checks it against the rigid kinematics.

materials:
  steel: {E: 210.0e9, nu: 0.3, density: 7850}

sections:
  rod: {material: steel, circle: {diameter: 0.006}}

nodes:
  O: [0, 0, 0]          # crank pivot, carries the crank body
  A: [0.15, 0, 0]       # crank pin, attached to the crank
  A2: [0.15, 0, 0]      # rod end at the crank pin (hinged to A)
  B: [0.45, 0, 0]       # rod end at the slider (hinged to S)
  S: [0.45, 0, 0]       # the slider

beams:
  rod: {section: rod, from: A2, to: B, elements: 8, orientation: [0, 0, 1]}

rigid_bodies:
  crank:
    node: O
    mass: 0.2
    center_of_mass: [0.075, 0, 0]
    inertia: [1.0e-5, 4.0e-4, 4.0e-4]     # a slender bar of 0.2 kg, 0.15 m, about its centre
    attached: [A]
  slider:
    node: S
    mass: 0.1
    inertia: [1.0e-5, 1.0e-5, 1.0e-5]

joints:
  crank_pivot: {type: hinge, nodes: [ground, O], axis: [0, 0, 1]}
  crank_pin: {type: hinge, nodes: [A, A2], axis: [0, 0, 1]}
  wrist_pin: {type: hinge, nodes: [B, S], axis: [0, 0, 1]}
  guide: {type: prismatic, nodes: [ground, S], axis: [1, 0, 0]}

# The drive starts at full speed (f'(0) = omega), so the initial velocities must agree with
# it. The solver would correct inconsistent ones (with a warning); giving them here says
# what they are. At theta = 0: the
# crank turns at omega about z, the pin A moves at omega r = 23.562 m/s along +y, the rod
# turns about the (momentarily still) slider at -omega r / l = -78.540 rad/s, its nodes move
# along y at omega r (1 - s/l). The slider is at rest. A follows O (attached: no entry).
initial:
  O: {angular_velocity: [0, 0, 157.07963267948966]}
  A2: {velocity: [0, 23.56194490192345, 0], angular_velocity: [0, 0, -78.53981633974483]}
  rod.1: {velocity: [0, 20.61670178918302, 0], angular_velocity: [0, 0, -78.53981633974483]}
  rod.2: {velocity: [0, 17.671458676442587, 0], angular_velocity: [0, 0, -78.53981633974483]}
  rod.3: {velocity: [0, 14.726215563702157, 0], angular_velocity: [0, 0, -78.53981633974483]}
  rod.4: {velocity: [0, 11.780972450961725, 0], angular_velocity: [0, 0, -78.53981633974483]}
  rod.5: {velocity: [0, 8.835729338221293, 0], angular_velocity: [0, 0, -78.53981633974483]}
  rod.6: {velocity: [0, 5.8904862254808625, 0], angular_velocity: [0, 0, -78.53981633974483]}
  rod.7: {velocity: [0, 2.9452431127404313, 0], angular_velocity: [0, 0, -78.53981633974483]}
  B: {angular_velocity: [0, 0, -78.53981633974483]}

functions:
  drive: {expression: "omega * t", constants: {omega: 157.07963267948966}}

motions:
  - {joint: crank_pivot, angle: 1, function: drive}

analysis:
  type: dynamic
  end: 0.08
  step: 0.0002
  integrator: {scheme: generalized-alpha, rho_inf: 0.9}

output:
  file: slider_crank.h5
