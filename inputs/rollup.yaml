mecano: 1
title: Roll-up of a cantilever by an end moment (pure bending, two full turns)
# A straight cantilever of length L = 10 along global x, clamped at the root, with a
# moment about global z at the tip: M(t) = 2 pi EI / L * t. Pure bending, so the curvature
# is uniform, kappa = M / EI, and the tip turns by theta = M L / EI = 2 pi t:
#   t = 1: the beam closes into a circle (tip back at the root, tip rotation 2 pi);
#   t = 2: it wraps twice around the same circle (radius L / (4 pi)), rotation 4 pi.
# Exact (elastica) tip position: x = (EI/M) sin(ML/EI), y = (EI/M) (1 - cos(ML/EI)).
# Units are any consistent set: lengths in m, forces in N, stiffness EI in N m^2, moment
# in N m. EA and GA are 1e4 times EI / L^2; they play no part since the axial and shear
# forces vanish in pure bending.
# Discrete solution: each element has exactly the curvature M / EI, so the nodes form a
# regular polygon of side L / 20 and the tip rotation is exactly M L / EI; the polygon
# closes exactly at t = 1 and t = 2. Between, the tip lies off the exact circle by the
# chord-versus-arc error, up to 7.5e-4 L in the first turn and 2.0e-3 L in the second
# (it goes as N^-2: 40 elements would give 5e-4 L).
#
# Increments: 20 equal ones to t = 2, so the tip turns by pi/5 (36 degrees) per increment.
# With the SE(3) update every increment converges in 3 iterations.

sections:
  strip:
    stiffness: {EA: 1.0e4, GA2: 1.0e4, GA3: 1.0e4, GJ: 1.0e2, EI2: 1.0e2, EI3: 1.0e2}

nodes:
  root: [0, 0, 0]
  tip: [10, 0, 0]

beams:
  strip:                         # inner nodes strip.1 ... strip.19
    section: strip
    from: root
    to: tip
    elements: 20
    orientation: [0, 0, 1]       # section axis 2 = global z: bending in x-y uses EI2

supports:
  root: clamp

functions:
  roll:                          # M(t) = 2 pi EI / L * t (N m): one turn per unit of t
    expression: "2 * pi * EI / L * t"
    constants: {EI: 100.0, L: 10.0}

loads:
  - {node: tip, moment: [0, 0, 1], function: roll}   # dead moment about global z

analysis:
  type: static
  steps: 20
  end: 2.0
  tolerance: 1.0e-8

output:
  file: rollup.h5
