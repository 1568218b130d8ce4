"""The MLS-MPM solver: the step kernels, their differentiable twin, and device state copy."""
