"""The robot: its MJCF (assets/), description constants and closed-form kinematics."""
