"""fishuav_attacker."""
