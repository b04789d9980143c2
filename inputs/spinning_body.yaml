mecano: 1
title: Free rigid body spinning about its intermediate axis (the Dzhanibekov effect)
# A free body (no supports, no loads) with principal moments 1 < 2 < 3 about its centre of
# mass, which is its node. It starts spinning at 10 rad/s about body axis 2, the axis of
# INTERMEDIATE inertia, with a small perturbation of 0.01 rad/s about axis 1.
#
# What it shows: rotation about the intermediate axis is unstable (Euler's equations,
# linearised about Omega = (0, w, 0), grow like exp(lambda t), lambda = w sqrt((J2 - J1)
# (J3 - J2) / (J1 J3)) = 5.77 rad/s here). The perturbation grows until the body flips:
# Omega_2 reverses from +10 to -10 in about 0.5 s, stays there ~1.4 s, and flips back,
# periodically (the "tennis racket" or Dzhanibekov effect), while the kinetic energy and
# the angular momentum (fixed in space) stay constant. The time between flips, about
# 2 ln(4 w / 0.01) / lambda ~ 2.6 s... depends on the logarithm of the perturbation.
# The exact motion in body axes is periodic; tests/verification/test_rigid_body.py
# compares it with an independent solution of Euler's equations (scipy, tight tolerance).
#
# Newmark (trapezoidal, no numerical damping) keeps the energy to O(h^2); with h = 0.002
# (0.02 rad per step) the flips stay in phase with the exact ones over several periods.

nodes:
  c: [0, 0, 0]

rigid_bodies:
  body:
    node: c
    mass: 1
    inertia: [1, 2, 3]        # principal moments about the centre of mass (the node)

initial:
  c: {angular_velocity: [0.01, 10, 0], frame: body}

analysis:
  type: dynamic
  end: 6
  step: 0.002
  integrator: newmark

output:
  file: spinning_body.h5
