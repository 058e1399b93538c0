# A formation sweep: the wedge of assets/formations/wedge5.yaml at 3 and 5 robots, the lead at half and full
# speed, two seeds, 10 s each, vision beside truth (16 runs, the truth ones instant).
#   fidtrack sweep assets/sweeps/formation_study.yaml --out fstudy [--workers 2]
name: formation_study
formation: ../formations/wedge5.yaml
duration: 10
modes: [vision, truth]
seed: [0, 1]
robots: [3, 5]
speed: [0.5, 1.0]
