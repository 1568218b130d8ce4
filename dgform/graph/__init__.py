"""RGB-D frame -> the paper's graphs (Section III-A), the same code for sim renders and ZED frames.

- ``abstraction``: ``extract_object_graph(rgb, depth, camera)`` -> 9-node ``ObjectGraph`` (board frame)
- ``height`` / ``segment``: the dough by height above the board plane, or by colour
- ``outline`` / ``contour`` / ``rectify``: footprint polygon and crossings, depth helpers
- ``dynamic``: ``DynamicGraph`` time sequences (demonstrations, rollouts, the app), numpy
- ``batch``: ``Obs``, the one batched graph type (torch tensors, the fixed typed adjacency) that
  ``DynamicGraph.batch()`` gives and the task, the agents and imitation exchange
"""
