# S3, the attacker starts outside the fleet and chases it (SPEC §5). End as in evade.
/**:
  ros__parameters:
    attacker:
      enabled: true
      start: [-20.0, -20.0, -20.0]  # m, world ENU (no ground plane)
    mission:
      scenario: chase
