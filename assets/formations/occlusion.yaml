# Issue 28's occlusion run: robot 1 follows robot 0 at 1.0 m, both straight along +X at 0.2 m/s; robot 2
# drives its own straight line (0.2 m/s along X, 0.086 m/s across) 0.3 m ahead of robot 1's camera, from
# 0.888 m to its left, so it passes between them: robot 0 is partly hidden from robot 1's camera from 8.3 s
# to 12.4 s and wholly hidden for 2.0 s, 9.33 s to 11.33 s (the top-view geometry of vision/formation/
# occlusion.py). hold_s 3 s: robot 1 bridges the gap on its filter's prediction.
#   fidtrack formation assets/formations/occlusion.yaml --out occlusion
name: occlusion
duration: 20
rate: 30
seed: 0
hold_s: 3.0
skip_s: 2.0
modes: [vision, truth]
robots:
  - {id: 0, start: [1.0, 0.0, 0.0], motion: {profile: straight, speed: 0.2}}
  - {id: 1, start: [0.0, 0.0, 0.0], follows: 0, separation: 1.0, bearing_deg: 0}
  - {id: 2, start: [0.4, 0.888, -0.4060980583176156], motion: {profile: straight, speed: 0.21770622407271686}}
