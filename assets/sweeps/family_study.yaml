# The family study (formerly bench/family_study.py): face recall against distance and relative heading, and
# wrong ids on marker-free frames, for four marker families on the default structure's 0.10 m face with a
# code sized for a one-cell quiet zone. 4 families x 3 scene sets = 12 cells, 144 frames each.
#   fidtrack sweep assets/sweeps/family_study.yaml --out study [--workers 2]
name: family_study
frames: 144
seed: 0
scenes: [envelope, far, clutter]
family: [DICT_4X4_50, DICT_5X5_100, tag25h9, tag36h11]
code_size: quiet-zone
noise: 2.0
blur: 0.5
solvers: [lowe]
distance_bins: [0.3, 0.55, 1.0, 1.4, 2.0, 2.5, 3.0, 3.5, 4.0]
heading_bins_deg: [-90, -60, -30, 0, 30, 60, 90]
chunk: 8
