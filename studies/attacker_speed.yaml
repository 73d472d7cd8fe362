# "How fast may the attacker be?" (issue 15): evade with dynamic vehicles, attacker speed ratio c x fleet size N,
# 20 seeds per cell (200 runs). python -m fishuav_swarm.sweep --plan studies/attacker_speed.yaml [--workers N]
# [--scheduler tcp://HOST:8786]; finished runs are skipped, so the same command resumes a stopped study.
scenario: evade
config: null
engine: reference
vehicle: dynamic
duration: null          # T_max = mission.max_time (300 s); a run also ends when the swarm reaches the target
layout: packed
seeds: 0:20
set:
  attacker.speed_ratio: [0.6, 0.8, 1.0, 1.2, 1.4]
  swarm.n: [27, 64]
out: sweeps/attacker-speed
keep_runs: false
domain_ids: 1:102
