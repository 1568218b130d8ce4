"""Scores of a dough state against a goal: the shape score, the paper's IoU/SDF/density terms, and
their kernels."""
