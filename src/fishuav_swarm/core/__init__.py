"""Pure swarm core (NumPy only, no rclpy), SPEC §3–§5, one concept per module.

params (SwarmParams, AttackerParams, MissionParams), rng (seeded streams, draw order), measurement (§3.1/§3.2),
weights (§3.4), atc (§3.2/§3.3), graph (§3.5 radio model, λ₂), zones (§4.1), frame (§4.2), edges (§4.3),
cohesion (§4.4), combination (§4.5/§4.5b), agent (the two-phase per-agent step, §4.7), lattice (§5),
metrics (§6). Per-agent functions take a leading batch axis B over agents.
"""
