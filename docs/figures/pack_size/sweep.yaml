# fishuav sweep plan: python -m fishuav_swarm.sweep --plan THIS_FILE reruns it (finished runs are
# skipped); `set` is the grid (the product of the value lists), `seeds` START:STOP or a list.
scenario: pack
config: null
engine: reference
vehicle: dynamic
duration: null
layout: packed
seeds: 0:10
set:
  attackers.count: [1, 2, 3, 4]
  attacker.tactic: [nearest, split, intercept]
out: /work/sweeps/pack-size
keep_runs: false
domain_ids: 1:102
