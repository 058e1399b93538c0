"""Line-feature laser SLAM (Anousaki & Kyriakopoulos, IAV 2004): laser logs, line extraction, line maps,
the SLAM loop and its metrics. Imports: numpy, scipy, :mod:`fidtrack.vision.geometry`, :mod:`fidtrack.vision.estimation2d`,
:mod:`fidtrack.vision.errors` only (no plotting, no file writing; :mod:`fidtrack.vision.slam.logs` reads logs).
"""
