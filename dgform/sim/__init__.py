"""The dough-rolling simulator: batched Taichi MLS-MPM dough and rolling pin, goals, metrics.

config (typed presets) -> env.DoughEnv (batched reset/step in the board frame) on top of ``mpm/``
(the solver's kernels, its differentiable twin, device state copy) and pin (kinematics);
initial_dough samples initial doughs; units converts the board frame to sim units; goals turns a goal
shape into targets; ``metrics/`` scores a state against a goal (the shape score first); scripted is
the back-and-forth rolling policy; ``render/`` draws RGB-D views; runs is the ``dgform sim`` job.
"""
