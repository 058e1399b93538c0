"""Planar estimation: the WLS pose from points and lines (compiled core), covariance intersection,
skid-steer dead reckoning. Imports: :mod:`fidtrack.vision.geometry`, :mod:`fidtrack.vision.errors`, numpy, numba.
"""
