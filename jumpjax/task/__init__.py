"""The task: target sampling (the training cylinder, the 726-point test grid, target files) and the accuracy metric (RPE)."""
