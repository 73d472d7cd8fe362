# Forest + attacker (SPEC §8.2, §4.6): the forest stand with the evade attacker starting inside the fleet;
# the attacker obeys the same avoidance rule (an obstacle is a refuge). End as in evade.
# Made by: python -m fishuav_swarm.obstacle_layout forest --count 24 --area 16,14,48,46 --radius 0.8,1.4 --min-gap 3.5 --keep-clear 50,50,50,6 --seed 3 
/**:
  ros__parameters:
    attacker:
      enabled: true
      start: [5.0, 5.0, 5.0]  # m, world ENU
    mission:
      scenario: forest_evade
      end_test: evade
    world:
      obstacles:
        names: [pillar_00, pillar_01, pillar_02, pillar_03, pillar_04, pillar_05, pillar_06, pillar_07, pillar_08, pillar_09, pillar_10, pillar_11, pillar_12, pillar_13, pillar_14, pillar_15, pillar_16, pillar_17, pillar_18, pillar_19, pillar_20, pillar_21, pillar_22, pillar_23]
        pillar_00: {shape: cylinder, center: [24.026, 39.128], radius: 0.851, z_min: -100.0, z_max: 100.0}
        pillar_01: {shape: cylinder, center: [19.945, 28.014], radius: 1.149, z_min: -100.0, z_max: 100.0}
        pillar_02: {shape: cylinder, center: [28.708, 30.507], radius: 0.868, z_min: -100.0, z_max: 100.0}
        pillar_03: {shape: cylinder, center: [34.594, 37.108], radius: 1.058, z_min: -100.0, z_max: 100.0}
        pillar_04: {shape: cylinder, center: [25.872, 15.262], radius: 1.218, z_min: -100.0, z_max: 100.0}
        pillar_05: {shape: cylinder, center: [26.107, 24.562], radius: 1.384, z_min: -100.0, z_max: 100.0}
        pillar_06: {shape: cylinder, center: [34.498, 29.159], radius: 1.335, z_min: -100.0, z_max: 100.0}
        pillar_07: {shape: cylinder, center: [18.158, 36.1], radius: 1.264, z_min: -100.0, z_max: 100.0}
        pillar_08: {shape: cylinder, center: [41.942, 34.751], radius: 0.931, z_min: -100.0, z_max: 100.0}
        pillar_09: {shape: cylinder, center: [41.468, 27.887], radius: 1.21, z_min: -100.0, z_max: 100.0}
        pillar_10: {shape: cylinder, center: [43.161, 18.272], radius: 1.255, z_min: -100.0, z_max: 100.0}
        pillar_11: {shape: cylinder, center: [35.378, 20.923], radius: 1.04, z_min: -100.0, z_max: 100.0}
        pillar_12: {shape: cylinder, center: [35.169, 43.953], radius: 1.174, z_min: -100.0, z_max: 100.0}
        pillar_13: {shape: cylinder, center: [19.565, 20.819], radius: 1.022, z_min: -100.0, z_max: 100.0}
        pillar_14: {shape: cylinder, center: [28.422, 42.257], radius: 1.033, z_min: -100.0, z_max: 100.0}
        pillar_15: {shape: cylinder, center: [43.105, 41.404], radius: 0.847, z_min: -100.0, z_max: 100.0}
        pillar_16: {shape: cylinder, center: [18.705, 42.826], radius: 1.366, z_min: -100.0, z_max: 100.0}
        pillar_17: {shape: cylinder, center: [34.944, 15.39], radius: 0.882, z_min: -100.0, z_max: 100.0}
        pillar_18: {shape: cylinder, center: [47.0, 26.757], radius: 0.912, z_min: -100.0, z_max: 100.0}
        pillar_19: {shape: cylinder, center: [17.961, 15.052], radius: 1.004, z_min: -100.0, z_max: 100.0}
        pillar_20: {shape: cylinder, center: [46.75, 37.217], radius: 0.833, z_min: -100.0, z_max: 100.0}
        pillar_21: {shape: cylinder, center: [23.766, 33.284], radius: 0.977, z_min: -100.0, z_max: 100.0}
        pillar_22: {shape: cylinder, center: [29.876, 19.598], radius: 0.817, z_min: -100.0, z_max: 100.0}
        pillar_23: {shape: cylinder, center: [29.128, 36.406], radius: 0.922, z_min: -100.0, z_max: 100.0}
