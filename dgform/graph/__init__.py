"""RGB-D frame -> the paper's graphs (Section III-A), the same code for sim renders and ZED frames.

- ``abstraction``: ``extract_object_graph(rgb, depth, camera)`` -> 9-node ``ObjectGraph`` (board frame)
- ``height`` / ``segment``: the dough by height above the board plane, or by colour
- ``outline`` / ``contour`` / ``rectify``: footprint polygon and crossings, depth helpers
- ``hetero``: batched ``HeteroGraph`` / ``HomoGraph`` torch tensors
- ``dynamic``: ``DynamicGraph`` time sequences (demonstrations, rollouts, the app)
"""
