"""One GRL jump: configuration, planner, controller, reward, the episode logic and its two engines."""
