"""Joints and imposed motions: constraint equations Phi(q, t) = 0 with Lagrange multipliers."""
