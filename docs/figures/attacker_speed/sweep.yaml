# fishuav sweep plan: python -m fishuav_swarm.sweep --plan THIS_FILE reruns it (finished runs are
# skipped); `set` is the grid (the product of the value lists), `seeds` START:STOP or a list.
scenario: evade
config: null
engine: reference
vehicle: dynamic
duration: null
layout: packed
seeds: 0:20
set:
  attacker.speed_ratio: [0.6, 0.8, 1.0, 1.2, 1.4]
  swarm.n: [27, 64]
out: /work/sweeps/attacker-speed
keep_runs: false
domain_ids: 1:102
