# Issue 28's string-stability run: an 8-robot column on the same figure eight (0.3 m/s, 60 s at 30 Hz),
# each robot 0.5 m straight behind the one before (at 1.0 m the chain would cut inside the 1.5 m turns until
# it folds: a follower of a leader on a circle of radius r runs on one of radius sqrt(r^2 - e^2)); the
# summary gives each link's error RMS over its leader link's.
#   fidtrack formation assets/formations/column8.yaml --out column8 [--workers 2]
name: column8
duration: 60
rate: 30
seed: 0
hold_s: 1.0
modes: [vision, truth]
lead: {profile: figure-eight, speed: 0.3, radius: 1.5}
shape: {kind: column, robots: 8, separation: 0.5}
