"""Planners that see the simulator's true state (privileged: simulation only, never on a robot).

They show how close to the goal the task lets anyone get, and label states for a learner to
imitate. Both act through the task's own episode (``dgform.task.episode``): K horizons, the pin reset
after each, the same per-step limits as every policy. ``sampling`` searches with copies of the state
on the batched simulator (CEM); ``gradient`` differentiates through the MLS-MPM step (Adam).
"""
