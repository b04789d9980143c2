mecano: 1
title: Heavy top (Cardona & Geradin 1988, section 8.1)
# A thin disk (radius a = 0.25, mass m = 15) on a massless rod of length l = 1 whose other
# end is a fixed pivot at the origin. Body frame = global frame at t = 0; the rod lies
# along +y, so the centre of mass starts at (0, 1, 0); the symmetry axis is body y.
# Inertia about the centre of mass: diag(m a^2/4, m a^2/2, m a^2/4). Gravity -9.81 along z.
# Initial angular velocity (0, 150, -60/13) rad/s: spin 150 about the axis, and a
# transverse component -J_spin * 150 / J_transverse,pivot = -60/13 (the authors' later
# papers on the same top). With it the rod swings down through the bottom (z ~ -1).
#
# The pivot is the body's reference node with its translations fixed (a spherical joint,
# until joints exist); the centre of mass is offset from it by `center_of_mass`.
#
# Steps: the paper's 100 steps of 0.05 with its damped Newmark (alpha = 0.05) -- that
# reproduces the paper's run, not the motion: at 150 rad/s the top turns 7.5 rad per step
# and the centre of mass at t = 5 is off by O(1). tests/verification/test_heavy_top.py
# measures the error against an independent solution and the step it takes for 1e-3.

nodes:
  pivot: [0, 0, 0]

rigid_bodies:
  disk:
    node: pivot
    mass: 15
    inertia: [0.234375, 0.46875, 0.234375]   # about the centre of mass, body axes
    center_of_mass: [0, 1, 0]

supports:
  pivot: [x, y, z]

initial:
  pivot: {angular_velocity: [0, 150, -4.615384615384615], frame: body}

loads:
  - {gravity: [0, 0, -9.81]}

analysis:
  type: dynamic
  end: 5.0
  step: 0.05
  integrator: {scheme: damped-newmark, alpha: 0.05}

output:
  file: heavy_top.h5
