"""Human demonstrations from real capture formats into the board frame.

``optitrack`` (Motive CSV), ``zed`` (rosbag2 MCAP, frame folders), ``board`` (board frame, wrist and
camera poses), ``sync`` (clock offset), ``rollouts`` (splitting), ``frame_processor`` (per-frame graph
and sync signal), ``importer`` (capture -> ``dgform.demos.dataset`` file); ``synth`` writes
captures in the same formats from the simulator (``dgform.cli.bench.demos`` writes analytic ones).
"""
