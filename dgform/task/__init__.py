"""The task the learner sees: a batched dough env with a goal per env, cameras, observations and rewards.

``goals`` samples the goal shapes (seeded, train / held-out disjoint) and parses ``--goal`` specs;
``world`` turns the simulator into observations (the paper's camera -> graph pipeline) and rewards.
Nothing here trains: ``dgform.learn`` and any other RL library sit on top.
"""
