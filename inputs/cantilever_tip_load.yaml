mecano: 1
title: Cantilever under a dead tip force normal to its axis (large-deflection elastica)
# A straight cantilever of length L = 10 along global x, clamped at the root, loaded at
# the tip by a dead (fixed-direction) force P along +y, P(t) = 10 t, so that the load
# parameter k = P L^2 / EI equals 10 t: k = 1 at t = 0.1, k = 5 at t = 0.5, k = 10 at
# t = 1. The reference is the inextensible, shear-rigid elastica (Mattiasson 1981):
# at k = 1, 5, 10 the tip moves by u/L = 0.05643, 0.38763, 0.55500 (towards the root) and
# v/L = 0.30172, 0.71379, 0.81061 (along the force); tests/verification/test_elastica.py
# recomputes these with scipy and compares.
# Units: any consistent set, e.g. lengths in m, forces in N, EI in N m^2.
#
# EA = GA = 1e5, so EA L^2 / EI = GA L^2 / EI = 1e5: stretching and shearing (strains
# ~ P / EA = 1e-4) move the tip by about 1e-4 L, so the beam is practically the
# inextensible, shear-rigid elastica. Much stiffer (e.g. EA L^2 / EI = 1e7) puts the
# round-off of the axial forces, ~ EA * 1e-16 per element, above tolerance * P: Newton
# then stalls at a scaled residual ~ 1e-7 and the run diverges.
# 40 elements: the two-node beam's discretisation error goes as N^-2; with 40 it is about
# 1e-4 of the tip displacement, well under the 0.5 % the test asks for (with 20 elements
# the increment from k = 3 to k = 4 needs one automatic halving).
# 10 equal increments, k = 1, 2, ..., 10, each converging in 4 to 8 Newton iterations.

sections:
  stiff:
    stiffness: {EA: 1.0e5, GA2: 1.0e5, GA3: 1.0e5, GJ: 1.0e2, EI2: 1.0e2, EI3: 1.0e2}

nodes:
  root: [0, 0, 0]
  tip: [10, 0, 0]

beams:
  cantilever:                    # inner nodes cantilever.1 ... cantilever.39
    section: stiff
    from: root
    to: tip
    elements: 40
    orientation: [0, 0, 1]       # section axis 2 = global z: bending in x-y uses EI2

supports:
  root: clamp

functions:
  ramp: {ramp: {start: 0, end: 1, from: 0, to: 1}}

loads:
  - {node: tip, force: [0, 10, 0], function: ramp}   # P = 10 t (N), dead, along +y

analysis:
  type: static
  steps: 10
  end: 1.0
  tolerance: 1.0e-8

output:
  file: cantilever_tip_load.h5
