"""Geometry: rigid transforms (``T_a_b``), rotations, the SE(3) update and one numerical Jacobian.

Imports: numpy and :mod:`fidtrack.vision.errors` only.
"""
