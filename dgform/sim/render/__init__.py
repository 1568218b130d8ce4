"""RGB-D views of the simulator: cameras and configs (``frames``), the Taichi kernels, and the NumPy
reference they are tested against."""
