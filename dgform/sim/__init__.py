"""The dough-rolling simulator: batched Taichi MLS-MPM dough and rolling pin, goals, metrics.

config (typed presets) -> env.DoughEnv (batched reset/step in the board frame) on top of mpm
(kernels) and pin (kinematics); initial_dough samples initial doughs; units converts the board
frame to sim units; goals turns a goal shape into targets; metrics scores a state against a goal;
scripted is the back-and-forth rolling policy; render draws RGB-D views; runs and commands are the
``dgform sim`` job (``dgform.bench`` times the simulator).
"""
