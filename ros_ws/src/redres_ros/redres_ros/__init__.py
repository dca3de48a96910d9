"""ROS 2 glue shared by the redres nodes (the math stays in redres_core)."""
