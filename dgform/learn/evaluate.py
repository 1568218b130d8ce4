"""Evaluation as in the paper's Table 2, and the deployment loop the app and ``dgform infer`` run.

Both run the same loop: observe (render -> graph) -> one short horizon (DGform: H waypoints from its
own predictions; baselines: step by step) -> execute in the simulator -> reset the pin -> next
rollout. Actions are the policy's means (deterministic).

``evaluate_policy``: test scenes (random initial shapes from the test seed set, disjoint from
training) seen by randomly placed cameras, K rollouts each; reward = the return summed over all
K x H steps (r_t = L_0 - L_t times the run's ``reward_scale``), and IoU, binary IoU, SDF and
density of the final state, means over scenes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from dgform.errors import InputError
from dgform.learn.checkpoint import Policy, sim_config
from dgform.learn.rollout import collect
from dgform.learn.train import goal_for
from dgform.learn.world import World, cameras_for
from dgform.progress import Progress, silent
from dgform.sim.env import DoughEnv
from dgform.sim.goals import Goal, GoalShape
from dgform.sim.scene import scene_seeds

TABLE_KEYS = ("reward", "iou", "binary_iou", "sdf", "density")


def evaluate_policy(policy: Policy, scenes: int = 4, rollouts: int = 2, seed: int = 0,
                    goal_radius_m: float | None = None, progress: Progress | None = None) -> dict:
    """Table 2 metrics of ``policy`` over ``scenes`` test scenes (batched), ``rollouts`` horizons each."""
    if scenes < 1 or rollouts < 1:
        raise InputError("evaluate", "scenes/rollouts", f"must be >= 1, got {scenes}/{rollouts}")
    progress = progress or silent()
    torch.set_num_threads(policy.cfg.threads)
    cfg = policy.cfg
    sim = sim_config(cfg, random_scenes=True)
    goal = goal_for(cfg, sim) if goal_radius_m is None else Goal.from_shape(
        GoalShape("disc", radii=(goal_radius_m, goal_radius_m)), sim)
    world = World(DoughEnv(sim, scenes), goal, cfg.policy.obs, occlusion=cfg.occlusion)
    world.reset(scene_seeds("test", scenes, start=seed * scenes),
                cameras_for(scenes, True, np.random.default_rng([seed, 0xE7A1])))
    horizon = cfg.sim_horizon(sim.horizon)
    ret = np.zeros(scenes)
    metrics: dict[str, np.ndarray] = {}
    for k in range(rollouts):
        seg = collect(policy.agent, world, horizon, policy.model_based, deterministic=True, record_graphs=False,
                      on_step=lambda s, n: progress.update(k + s / n, rollouts, f"rollout {k + 1}/{rollouts}"))
        ret += seg.rewards.sum(axis=0) * cfg.ppo.reward_scale
        metrics = seg.metrics
        world.reset_pin()
    out = {"algo": cfg.algo, "reward": float(ret.mean()), "scenes": scenes, "rollouts": rollouts}
    for key in TABLE_KEYS[1:]:
        out[key] = float(metrics[key].mean())
    out["per_scene_reward"] = ret.tolist()
    return out


@dataclass
class RolloutRecord:
    """One rollout of the deployment loop (one env)."""

    waypoints: np.ndarray  # [H,2,7] commanded handle poses
    predicted_obj: np.ndarray | None  # [H,9,4] the model's predicted graph after each step (DGform only)
    observed_obj: np.ndarray  # [H,9,4] the simulated dough's graph after each step
    observed_ok: np.ndarray  # [H]
    start_obj: np.ndarray  # [9,4] the graph observed before the rollout
    metrics: dict[str, float]


@dataclass
class InferenceResult:
    algo: str
    goal_obj: np.ndarray  # [9,4]
    rollouts: list[RolloutRecord] = field(default_factory=list)

    @property
    def waypoints(self) -> np.ndarray:
        """[K,H,2,7] for ``dgform plan``."""
        return np.stack([r.waypoints for r in self.rollouts])

    @property
    def prediction_error_m(self) -> float | None:
        """Mean distance (x, y, height) between predicted and simulated graph nodes, where both exist."""
        errs = [node_error(r.predicted_obj, r.observed_obj, r.observed_ok) for r in self.rollouts
                if r.predicted_obj is not None]
        errs = [e for e in errs if e is not None]
        return float(np.mean(errs)) if errs else None


def node_error(pred: np.ndarray, obs: np.ndarray, ok: np.ndarray) -> float | None:
    if not ok.any():
        return None
    return float(np.linalg.norm(pred[ok, :, :3] - obs[ok, :, :3], axis=-1).mean())


def run_inference(policy: Policy, env: DoughEnv, goal: Goal, rollouts: int, progress: Progress | None = None,
                  camera=None) -> InferenceResult:
    """The deployment loop on a single-env ``env`` in its current state; the reward counts from here."""
    if env.n_envs != 1:
        raise InputError("run_inference", "env", f"needs a single-env DoughEnv, got {env.n_envs} envs")
    if rollouts < 1:
        raise InputError("run_inference", "rollouts", f"must be >= 1, got {rollouts}")
    trained_particles = sim_config(policy.cfg).n_particles
    if policy.cfg.policy.obs == "particles" and env.cfg.n_particles != trained_particles:
        raise InputError("run_inference", "env", f"{policy.algo} reads every particle: it needs a "
                         f"{trained_particles}-particle sim ({policy.cfg.preset} preset), got {env.cfg.n_particles}")
    progress = progress or silent()
    torch.set_num_threads(policy.cfg.threads)
    world = World(env, goal, policy.cfg.policy.obs, cameras=None if camera is None else [camera],
                  occlusion=policy.cfg.occlusion)
    horizon = policy.cfg.sim_horizon(env.cfg.horizon)
    result = InferenceResult(policy.algo, world.goal_obj[0].numpy().copy())
    total = 0.0
    for k in range(rollouts):
        seg = collect(policy.agent, world, horizon, policy.model_based, deterministic=True,
                      on_step=lambda s, n: progress.update(k + s / n, rollouts, f"rollout {k + 1}/{rollouts}"))
        world.reset_pin()
        total += float(seg.rewards[:, 0].sum()) * policy.cfg.ppo.reward_scale
        pred = None if seg.pred_obj is None else seg.pred_obj[:, 0]
        m = {key: float(seg.metrics[key][0]) for key in TABLE_KEYS[1:]}
        m["reward"] = total
        if pred is not None:
            m["prediction_error_m"] = node_error(pred, seg.obs_obj[1:, 0], seg.obs_ok[1:, 0])
        result.rollouts.append(RolloutRecord(seg.waypoints[:, 0], pred, seg.obs_obj[1:, 0], seg.obs_ok[1:, 0],
                                             seg.obs_obj[0, 0], m))
    return result
