"""Shared utilities every layer uses: errors, atomic writes, bounded file readers, progress, timing,
the Taichi runtime, the rig's frames and the pinhole camera."""
