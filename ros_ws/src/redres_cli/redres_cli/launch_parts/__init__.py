"""The parts of ``redres launch``; the sequence that uses them is :mod:`redres_cli.launcher`.

- :mod:`.errors`: the launch's errors and their exit codes;
- :mod:`.graphs`: the graph shapes (composed, separate) and the default;
- :mod:`.children`: the child processes (start-up prefix, stop, exit descriptions) and the
  launcher's own SIGINT/SIGTERM flag;
- :mod:`.dds`: the Fast DDS profile every participant of a launch uses;
- :mod:`.domain`: which ``ROS_DOMAIN_ID`` a launch takes, and refusing one that is taken;
- :mod:`.rundir`: the run folder (params, handshake files with the recorder, logs, stats);
- :mod:`.probe`: the launcher's rclpy node (endpoint checks, another graph, transitions);
- :mod:`.progress`: the progress line on a terminal;
- :mod:`.counts`: the check that the bag holds exactly what every node published.

Each is one job, small enough to read at once. None imports ROS at module level: rclpy
and the message packages are imported where a probe is made or used.
"""
