mecano: 1
title: Spin-up of a flexible beam (Simo & Vu-Quoc 1986)
# A beam of length 10 clamped to a hub that a hinge at the origin turns about z; the hub
# angle is imposed (a prescribed spin-up), the beam's motion is the answer. Data of
# Simo & Vu-Quoc, "On the dynamics of flexible beams under large overall motions -- the
# plane case: Part II" (J. Appl. Mech. 53, 1986), consistent units:
#
#   EA = 2.8e7, GA = 1.0e7, EI = 1.4e4, rho A = 1.2, rho I = 6.0e-4 (= rho A * I / A,
#   I / A = EI / EA = 5e-4), L = 10.
#
# GJ and the out-of-plane data are not in the plane problem; they are set equal to the
# in-plane ones (the motion stays in the x-y plane: no load leaves it).
#
# The hub angle (rad) is the paper's drive, smooth to the second derivative at Ts:
#   theta(t) = ws/Ts (t^2/2 + (Ts/(2 pi))^2 (cos(2 pi t/Ts) - 1))    t < Ts
#            = ws (t - Ts/2)                                           t >= Ts
# with ws = 4 rad/s, Ts = 15 s (Simo & Vu-Quoc; Kane, Ryan & Banerjee 1987 use 6 rad/s on
# a different beam). The beam starts at rest along +x, f'(0) = 0, so rest is consistent.
#
# The beam's root node `hub` is the hinge's second end: hinge and beam share it, i.e. the
# beam is clamped to the hub (a hinge locks the two rotations normal to its axis and the
# drive locks the third). 10 elements, generalized-alpha (index-3 constraints), h = 0.01
# to t = 30. The first bending frequency of the cantilever, 3.516 sqrt(EI / rho A) / L^2 =
# 3.80 rad/s (0.6 Hz), is resolved by 165 steps per period.

sections:
  beam:
    stiffness: {EA: 2.8e7, GA2: 1.0e7, GA3: 1.0e7, GJ: 1.4e4, EI2: 1.4e4, EI3: 1.4e4}
    inertia: {mass: 1.2, J2: 6.0e-4, J3: 6.0e-4}

nodes:
  hub: [0, 0, 0]
  tip: [10, 0, 0]

beams:
  beam: {section: beam, from: hub, to: tip, elements: 10, orientation: [0, 0, 1]}

joints:
  hub: {type: hinge, nodes: [ground, hub], axis: [0, 0, 1]}

functions:
  spinup:
    piecewise:
      - {until: 15, expression: "ws/Ts * (t^2/2 + (Ts/(2*pi))^2 * (cos(2*pi*t/Ts) - 1))"}
      - {expression: "ws * (t - Ts/2)"}
    constants: {ws: 4, Ts: 15}

motions:
  - {joint: hub, angle: 1, function: spinup}

analysis:
  type: dynamic
  end: 30
  step: 0.01
  integrator: {scheme: generalized-alpha, rho_inf: 0.9}

output:
  file: spin_up.h5
