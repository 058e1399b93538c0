"""Detection: backends (OpenCV ArUco, AprilTag 3), corner refinement, the detector's stages, grouping
of faces per robot, single-face poses. Imports: :mod:`markers`, :mod:`fidtrack.vision.geometry`, :mod:`fidtrack.vision.camera`.
"""
