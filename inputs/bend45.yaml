mecano: 1
title: Cantilever 45-degree bend (Cardona & Geradin 1988, section 8.2)
# Arc of radius 100 in the horizontal x-y plane, clamped at the origin with its tangent
# along +y, centre (100, 0, 0): the frame of the paper's Table I. Unit square section,
# E = 1e7, nu = 0, 8 straight elements, tip force 600 along +z in 6 equal increments.
# Section: A = 1, I2 = I3 = 1/12, J = 0.1406 (Saint-Venant, square), shear areas = A
# (shear factor 1, as in the Exudyn peer model; Cowper's 5/6 moves the tip by < 1e-3).

materials:
  steel: {E: 1.0e7, nu: 0.0}

sections:
  unit-square:
    material: steel
    rectangle: {width: 1.0, height: 1.0}
    shear_factor: 1.0

nodes:
  root: [0, 0, 0]
  tip: [29.289321881345245, 70.71067811865476, 0]

beams:
  bend:
    section: unit-square
    from: root
    to: tip
    elements: 8
    arc: {center: [100, 0, 0]}
    orientation: [0, 0, 1]

supports:
  root: clamp

loads:
  - {node: tip, force: [0, 0, 600]}      # dead load, scaled by the default ramp f(t) = t

analysis:
  type: static
  steps: 6
  tolerance: 1.0e-8

output:
  file: bend45.h5
