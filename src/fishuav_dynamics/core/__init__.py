"""Pure vehicle core (no rclpy): parameters, frames, compiled kernels, state and simulate."""
