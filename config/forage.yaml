# S1, foraging without an attacker (thesis §5.2.1). End: centroid within 5 m of the target and all within 15 m.
/**:
  ros__parameters:
    attacker:
      enabled: false
    mission:
      scenario: forage
      end_test: forage
