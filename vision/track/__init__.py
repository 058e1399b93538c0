"""Tracking: leader-follower kinematics, the filters (DUKF, joint UKF, EKF), scenarios, the simulator.
Imports: :mod:`fidtrack.vision.geometry`, :mod:`fidtrack.vision.estimation2d`, filterpy; never I/O or plotting.
"""
