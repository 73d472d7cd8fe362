# Wall (SPEC §8.2): a wall across y = 30 m (1 m thick, x from -40 to 100 m, z +-100 m) with an 8 m gap
# centred on x = 18 m, off the straight line to the target; forage, no attacker.
# Made by: python -m fishuav_swarm.obstacle_layout wall --axis y --at 30 --span -40,100 --gap-center 18 --gap 8 --thickness 1 
/**:
  ros__parameters:
    attacker:
      enabled: false
    mission:
      scenario: wall
      end_test: forage
    world:
      obstacles:
        names: [wall_lo, wall_hi]
        wall_lo: {shape: box, min: [-40.0, 29.5, -100.0], max: [14.0, 30.5, 100.0]}
        wall_hi: {shape: box, min: [22.0, 29.5, -100.0], max: [100.0, 30.5, 100.0]}
