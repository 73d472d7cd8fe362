# The pack of pack.yaml with the split tactic (SPEC §8.3): a greedy assignment each step (the closest attacker-UAV
# pair first, then the closest among the rest), so the three attackers chase three different UAVs.
# End as in evade: the survivors' centroid within 1.5 r_p = 15 m of the target. A fourth entry (above the
# lattice) is in the pool for studies of K: --set attackers.count=1,2,3,4 flies the first K.
/**:
  ros__parameters:
    attacker:
      enabled: true
      speed_ratio: 0.8             # c of every entry that sets none [1]
      tactic: split
    attackers:
      names: [west, south, ahead, above]  # attacker j = the j-th name: /attacker/odom, /attacker_1/odom, ...
      count: 3                     # the first 3 fly [1]
      west: {start: [-15.0, 6.0, 6.0]}   # m, world ENU
      south: {start: [6.0, -15.0, 6.0]}  # m
      ahead: {start: [25.0, 25.0, 6.0]}  # m, between the lattice and the target
      above: {start: [6.0, 6.0, 27.0]}   # m
    mission:
      scenario: pack_split
      end_test: evade
