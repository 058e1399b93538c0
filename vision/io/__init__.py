"""File formats, one module per format: the one place that knows how each file fidtrack reads or writes is laid
out. The rest of the package imports them.

* :mod:`~fidtrack.vision.io.images`: image files and bytes, read whole or refused (:class:`ImageError`), and
  ``to_gray8`` (any image array -> grey uint8);
* :mod:`~fidtrack.vision.io.calibration`: OpenCV FileStorage and ROS ``camera_info`` YAML, read into plain
  :class:`~fidtrack.vision.io.calibration.CameraCalibration` records and written from arrays;
* :mod:`~fidtrack.vision.io.bags`: ROS 1 and ROS 2 bags (``rosbags``): open, topic choice, stamps, and the
  image, camera_info, odometry and laser-scan messages;
* :mod:`~fidtrack.vision.io.scans`: the laser-log records (:class:`Scan`, :class:`LaserLog`) every laser reader
  returns, and :class:`LogError`;
* :mod:`~fidtrack.vision.io.carmen`: CARMEN laser logs (FLASER, RLASER, ROBOTLASER1, ODOM);
* :mod:`~fidtrack.vision.io.laser`: a laser log by its path (CARMEN text or ROS bag);
* :mod:`~fidtrack.vision.io.tum`: TUM trajectories, the one reader and the one writer (``live --tum``,
  ``track --tum`` and ``slam``);
* :mod:`~fidtrack.vision.io.relations`: relation files (Kuemmerle et al. 2009);
* :mod:`~fidtrack.vision.io.jsonl`: JSON-lines result files that survive being killed (append, resume).

Every part of the package but ``markers`` may import these modules (detect, pose, slam, render, the application ...), so they import
nothing of fidtrack but :mod:`fidtrack.vision.errors` and :mod:`fidtrack.vision.config`, and each other; the
third-party packages they need (numpy, OpenCV, yaml, rosbags) are imported where used. They return and accept
plain data (numpy arrays, dicts, the small frozen records defined here); the model-level wrappers
(``load_camera(path) -> CameraModel``, ``save_camera``) are :mod:`fidtrack.vision.camera.files`'.

This package face imports none of its modules: ``import fidtrack.vision.io.images`` loads that format alone.
"""
