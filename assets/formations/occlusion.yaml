# Issue 28's occlusion run: robot 1 follows robot 0 at 1.0 m, both straight along +X at 0.2 m/s; robot 2
# drives its own straight line (0.2 m/s along X, 0.06 m/s across) from 0.6 m ahead of robot 1 and 0.66 m to
# the left, so it passes between them and hides robot 0 from robot 1's camera for about 2 s.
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
  - {id: 2, start: [0.6, 0.66, -0.2914567944778671], motion: {profile: straight, speed: 0.20880613017821101}}
