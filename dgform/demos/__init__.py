"""Demonstrations: the dataset format, teleoperated and planner recordings, the robot plans they
teach, and import from real captures (``capture``)."""
