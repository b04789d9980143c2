mecano: 1
title: Right-angle beam in free flight (after Simo & Vu-Quoc 1988)
# An L-shaped beam of two members of length 10, joined rigidly at the elbow, in free space
# (no supports, no gravity). Section data of Simo & Vu-Quoc's free-flying examples:
# EA = GA = 1e6, EI = GJ = 1e3, mass rho A = 1 and rotary inertia rho I = 10 per unit
# length (diag(20, 10, 10) in the section frame: J2 = J3 = 10, axis 1 gets J2 + J3).
#
# Loads: a VARIANT documented here (the original's exact load vectors and geometry are not
# reproduced from the paper): at the elbow a dead force (0, 0, 10) f(t) and a dead moment
# (0, 100, 200) f(t), with the triangular history f = t / 2.5 up to t = 2.5, back to 0 at
# t = 5, zero after (impulse 2.5 per unit amplitude). Then free flight: the beam translates
# out of its plane (momentum 25 along z, mass 20) while it tumbles (about 2 rad/s about z
# at first) and vibrates; by t = 15 nodes have turned by more than 2 pi.
#
# Units: any consistent set. 10 elements per member. Newmark (trapezoidal) by default;
# tests/verification/test_free_flight.py also runs it with generalized-alpha rho_inf = 0.9
# and measures momentum and energy conservation after the loads end.

sections:
  member:
    stiffness: {EA: 1.0e6, GA2: 1.0e6, GA3: 1.0e6, GJ: 1.0e3, EI2: 1.0e3, EI3: 1.0e3}
    inertia: {mass: 1.0, J2: 10.0, J3: 10.0}

nodes:
  A: [0, 10, 0]
  elbow: [0, 0, 0]
  C: [10, 0, 0]

beams:
  first:                         # A -> elbow, inner nodes first.1 ... first.9
    section: member
    from: A
    to: elbow
    elements: 10
    orientation: [0, 0, 1]
  second:                        # elbow -> C, inner nodes second.1 ... second.9
    section: member
    from: elbow
    to: C
    elements: 10
    orientation: [0, 0, 1]

functions:
  triangle: {table: [[0, 0], [2.5, 1], [5, 0]]}

loads:
  - {node: elbow, force: [0, 0, 10], function: triangle}
  - {node: elbow, moment: [0, 100, 200], function: triangle}

analysis:
  type: dynamic
  end: 15.0
  step: 0.05
  integrator: newmark
  beam_mass: lumped

output:
  file: free_flying_beam.h5
