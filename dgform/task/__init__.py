"""The task the learner sees: a batched dough env with a goal per env, cameras, observations and rewards.

``goal_distribution`` samples the goal shapes (seeded, train / held-out disjoint) and parses ``--goal``
specs; ``actions`` is what an action means (handle displacements, executed as the simulator does);
``world`` turns the simulator into observations (the paper's camera -> graph pipeline, batched as
``dgform.graph.batch.Obs``) and rewards; ``controllers`` are the hand-written controllers (scripted stroke, expert); ``splits`` draws a split's
scenes, cameras and goals; ``episode`` runs any policy through K horizons; ``planners`` see the true state; ``gym_env`` is the
gymnasium vector env ``DGform/DoughRolling-v0``.
Nothing here trains: ``dgform.learn`` and any other RL library sit on top.
"""
