"""redres core: the ROS-free model, law, trajectories, simulator and verdict."""

__version__ = "0.1.0"
