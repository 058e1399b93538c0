"""Formations of N robots from vision alone: the formation as data (:mod:`.model`), its graph (:mod:`.graph`),
the controllers (:mod:`.control`), the line-of-sight geometry (:mod:`.occlusion`) and the simulation loop
(:mod:`.simulate`). No I/O and no rendering: the camera that feeds the followers is a sensor object the
application passes in (:mod:`fidtrack.vision.app.formation_run`)."""
