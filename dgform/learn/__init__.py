"""DGform policy learning (paper Sections III-B to III-D and the Table 2 experiments).

Reading order: ``config`` (every number) -> ``registry`` (one config per algorithm, by name)
-> ``features`` (fixed normalisation of observations) -> ``gcn`` and ``networks`` (the heterogeneous GCN
model, the baselines' networks, ``make_agent``) -> ``losses`` (pure functions) -> ``rollout``
(model-based or step-by-step horizons in a ``dgform.task`` world) -> ``imitation`` (demonstration batches) -> ``train`` (the algorithm, top to
bottom) -> ``checkpoint`` and ``evaluate`` (Table 2, the deployment loop).

The app's entry points: ``train.train(cfg, progress, on_metrics)``, ``checkpoint.load_policy(path)``,
``evaluate.run_inference(policy, env, goal, rollouts, progress)``, ``evaluate.evaluate_policy``.
Submodules import torch; this package module does not, so ``dgform --help`` stays fast.
"""
