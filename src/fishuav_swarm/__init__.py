"""fishuav_swarm."""
