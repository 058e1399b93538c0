# Issue 28's first acceptance run: a 5-robot wedge behind a lead robot on a figure eight at 0.3 m/s,
# 60 s at 30 Hz, every follower's camera rendered. Robot 0 leads; the left arm 1, 3 and the right arm 2, 4
# each follow the robot ahead on their arm at 1.0 m and a bearing of -+20 deg.
#   fidtrack formation assets/formations/wedge5.yaml --out wedge5 [--workers 2]
name: wedge5
duration: 60
rate: 30
seed: 0
hold_s: 1.0
modes: [vision, truth, raw]
lead: {profile: figure-eight, speed: 0.3, radius: 1.5}
shape: {kind: wedge, robots: 5, separation: 1.0, bearing_deg: 20}
