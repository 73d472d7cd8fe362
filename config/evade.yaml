# S2, the attacker starts inside the fleet (Table 5.2). End: survivors' centroid within 1.5 r_p = 15 m of target.
/**:
  ros__parameters:
    attacker:
      enabled: true
      start: [5.0, 5.0, 5.0]    # m, world ENU
    mission:
      scenario: evade
