"""RGB-D frame -> the paper's graphs (Section III-A), the same code for sim renders and ZED frames.

- ``abstraction``: ``extract_object_graph(rgb, depth, camera)`` -> 9-node ``ObjectGraph`` (board frame)
- ``segment`` / ``contour`` / ``rectify``: colour segmentation, crossings, board-plane footprint
- ``hetero``: batched ``HeteroGraph`` / ``HomoGraph`` torch tensors
- ``dynamic``: ``DynamicGraph`` time sequences (demonstrations, rollouts, the app)
- ``observe``: simulator state -> rendered frame -> graph batch
"""
