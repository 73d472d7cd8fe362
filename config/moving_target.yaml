# Moving target (SPEC §8.1): the food circles mission.target (radius 20 m, 0.8 m/s, counter-clockwise);
# the school tracks it with the constant-velocity diffusion estimator and the pursuit feed-forward. Forage,
# no attacker; the end test is against the target's current position.
/**:
  ros__parameters:
    attacker:
      enabled: false
    swarm:
      target_estimator: constant_velocity
    mission:
      scenario: moving_target
      end_test: forage
      target_motion:
        kind: circle
        radius: 20.0  # m
        speed: 0.8  # m/s
