"""Pure attacker core (NumPy only, no rclpy): chase (SPEC §4.6)."""
