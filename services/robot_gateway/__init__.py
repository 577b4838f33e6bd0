"""The robot_gateway service."""
