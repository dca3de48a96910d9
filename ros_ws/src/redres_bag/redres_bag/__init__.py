"""redres bags: rosbag2 layout with MCAP storage, written and read without rclpy.

:mod:`redres_bag.bagio` holds the metadata, the writer, the fast reader and its CDR decoder
and repair; :mod:`redres_bag.headless` writes the bag of a headless run and owns the bag
paths (default folder, refusing to overwrite).
"""
