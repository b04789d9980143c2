mecano: 1
title: Free rigid body spinning about its intermediate axis (the Dzhanibekov effect)
# A free body (no supports, no loads) with principal moments 1 < 2 < 3 about its centre of
# mass, which is its node. It starts spinning at 10 rad/s about body axis 2, the axis of
# INTERMEDIATE inertia, with a small perturbation of 0.01 rad/s about axis 1.
#
# What it shows: rotation about the intermediate axis is unstable (Euler's equations,
# linearised about Omega = (0, w, 0), grow like exp(lambda t), lambda = w sqrt((J2 - J1)
# (J3 - J2) / (J1 J3)) = 5.77 rad/s here). The perturbation grows until the body flips
# over: Omega_2 reverses from +10 to -10 rad/s, stays there, and flips back, periodically
# (the "tennis racket" or Dzhanibekov effect), while the kinetic energy (50) and the
# angular momentum vector (fixed in space, |L| = 20) stay constant. In the exact motion
# Omega_2 changes sign at t = 1.436, 4.309 and 7.182 (every 2.873, a period that grows
# like ln(1 / perturbation)).
#
# Newmark (the trapezoidal rule, no numerical damping) with h = 0.004 (0.04 rad per step):
# tests/verification/test_rigid_body.py compares the run with an independent solution of
# Euler's equations (scipy DOP853, rtol = atol = 1e-12): the three flips happen within a
# few 1e-4 of the exact times, and energy and |L| stay within O(h^2) of their start.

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
  end: 8
  step: 0.004
  integrator: newmark

output:
  file: spinning_body.h5
