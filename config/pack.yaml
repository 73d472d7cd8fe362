# A pack (SPEC §8.3): three attackers close in on the fleet from three sides of the start lattice (west,
# south and ahead, between the fleet and the target), each chasing its nearest UAV (the thesis's tactic).
# End as in evade: the survivors' centroid within 1.5 r_p = 15 m of the target. A fourth entry (above the
# lattice) is in the pool for studies of K: --set attackers.count=1,2,3,4 flies the first K.
/**:
  ros__parameters:
    attacker:
      enabled: true
      speed_ratio: 0.8             # c of every entry that sets none [1]
      tactic: nearest
    attackers:
      names: [west, south, ahead, above]  # attacker j = the j-th name: /attacker/odom, /attacker_1/odom, ...
      count: 3                     # the first 3 fly [1]
      west: {start: [-15.0, 6.0, 6.0]}   # m, world ENU
      south: {start: [6.0, -15.0, 6.0]}  # m
      ahead: {start: [25.0, 25.0, 6.0]}  # m, between the lattice and the target
      above: {start: [6.0, 6.0, 27.0]}   # m
    mission:
      scenario: pack
      end_test: evade
