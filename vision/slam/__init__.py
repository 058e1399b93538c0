"""Line-feature laser SLAM (Anousaki & Kyriakopoulos, IAV 2004): line extraction, line maps, the SLAM loop and
its metrics, over the :class:`~fidtrack.vision.io.scans.Scan` records that :mod:`fidtrack.vision.io` reads from
CARMEN logs and ROS bags. Imports: numpy, scipy, :mod:`fidtrack.vision.geometry`,
:mod:`fidtrack.vision.estimation2d`, :mod:`fidtrack.vision.errors` only (no plotting, no file reading or writing).
"""
