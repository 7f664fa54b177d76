"""Work on a real robot: the episode loop, recording a demonstration by hand-guiding, the
robot doctor and SAC training on the robot."""
