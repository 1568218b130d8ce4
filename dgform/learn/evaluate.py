"""Evaluation as in the paper's Table 2, and the deployment loop the app and ``dgform infer`` run.

Both run the same loop: observe (render -> graph) -> one short horizon (DGform: H waypoints from its
own predictions; baselines: step by step) -> execute in the simulator -> reset the pin -> next
rollout. Actions are the policy's means (deterministic).

``evaluate_policy`` runs held-out sets that each change one thing from a reference setup (the
paper's 0.3 x 0.3 x 0.1 m box, the unjittered camera, a 0.23 m disc goal at the board centre):
``initial`` random initial shapes (test scene seeds), ``camera`` random camera poses, ``goal``
held-out goals (test goal seeds), ``all`` the three at once. Every metric is reported as mean and
std over the scenes. ``reward`` is the episode's return (percent of the initial loss removed,
``World``); ``paper_reward``, ``sdf_paper`` and ``density_paper`` are PlasticineLab's reward
(sum over steps of L_0 - L_t) and losses on its particle-mass scale, to sit beside Table 2.

``HAND_WRITTEN`` controllers (``dgform.task.controllers``) run through the same loop: the scripted
back-and-forth stroke and the graph-reading expert that records demonstrations, the bars a learned
policy must clear.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import torch

from dgform.core.errors import InputError
from dgform.learn.checkpoint import Policy, sim_config
from dgform.learn.rollout import AgentPolicy
from dgform.core.progress import Progress, silent
from dgform.sim.env import DoughEnv
from dgform.sim.goals import GoalShape
from dgform.task.controllers import controller_policy
from dgform.task.episode import RELEASE_STEPS, SCORE_KEYS, EpisodeResult, run_episode
from dgform.task.splits import SPLITS, Split, draw_split
from dgform.task.world import World

TABLE_KEYS = ("reward", "iou", "binary_iou", "sdf", "density")
REPORT_KEYS = TABLE_KEYS + SCORE_KEYS + ("binary_iou_gain", "paper_reward", "sdf_paper", "density_paper")
HAND_WRITTEN = ("scripted", "expert")


def summary_at(result: EpisodeResult, world: World, k: int) -> dict[str, np.ndarray]:
    """Per-scene metrics of ``REPORT_KEYS`` after the first ``k`` horizons of an episode."""
    end = result.horizons[k - 1].metrics
    per_scene = {"reward": sum(h.rewards.sum(axis=0) for h in result.horizons[:k]),
                 "binary_iou_gain": end["binary_iou"] - result.start["binary_iou"],
                 "sdf_paper": end["sdf"] * world.paper_scale, "density_paper": end["density"] * world.paper_scale}
    per_scene.update({key: end[key] for key in TABLE_KEYS[1:]})
    per_scene.update(result.scores_after(k))
    per_scene["paper_reward"] = result.paper_returns[k - 1]
    return per_scene


def mean_std(per_scene: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    return {k: {"mean": float(np.mean(v)), "std": float(np.std(v))} for k, v in per_scene.items()}


def task_policy(policy: Policy | str, seed: int = 0, closed_loop: bool = False):
    """A checkpoint's agent, or a hand-written controller by name, as a task policy. ``closed_loop``:
    a model-based agent observes and acts at every step instead of executing the horizon its dynamics
    imagined from the first observation (what the open-loop plan costs it)."""
    if isinstance(policy, str):
        if policy not in HAND_WRITTEN:
            raise InputError("evaluate", "policy", f"a hand-written controller is one of {HAND_WRITTEN}, got {policy!r}")
        return controller_policy(policy, seed)
    model_based = policy.model_based and not closed_loop
    return AgentPolicy(policy.agent, model_based, policy.algo + (" (closed loop)" if closed_loop else ""))


def evaluate_split(policy, split: Split = "all", scenes: int = 8, rollouts: int | None = None,
                   seed: int = 0, goal: str | None = None, cfg=None, progress: Progress | None = None,
                   report_at: Sequence[int] = (), closed_loop: bool = False) -> dict:
    """Table 2 metrics and the shape scores (mean and std over ``scenes``) of ``policy`` on one held-out
    split, ``rollouts`` short horizons per scene (default: the K it trained with). ``policy`` is a
    checkpoint's ``Policy``, a ``HAND_WRITTEN`` controller's name (with a ``cfg``), or any task policy
    (``dgform.task.episode.Policy``, with a ``cfg``: the planners). ``report_at`` adds the metrics
    after fewer horizons (``at_k``: K -> metrics), from the same episode; ``closed_loop``: see
    ``task_policy``."""
    if scenes < 1 or (rollouts is not None and rollouts < 1):
        raise InputError("evaluate", "scenes/rollouts", f"must be >= 1, got {scenes}/{rollouts}")
    progress = progress or silent()
    trained = isinstance(policy, Policy)
    cfg = policy.cfg if trained else cfg
    if cfg is None:
        raise InputError("evaluate", "cfg", "a hand-written controller or planner needs the task's config")
    actor = task_policy(policy, seed, closed_loop) if trained or isinstance(policy, str) else policy
    torch.set_num_threads(cfg.threads)
    rollouts = rollouts or cfg.task.horizons
    if any(k < 1 or k > rollouts for k in report_at):
        raise InputError("evaluate", "report_at", f"every K must lie in [1, {rollouts}], got {list(report_at)}")
    draw = draw_split(split, scenes, seed, goal, cfg.task.goals)
    world = draw.world(sim_config(cfg, random_scenes=False), cfg.policy.obs if trained else "hetero", cfg.task.occlusion)
    horizon = cfg.task.sim_horizon(world.env.cfg.horizon)
    result = run_episode(world, actor, rollouts, horizon, release_steps=RELEASE_STEPS,
                         on_step=lambda s, n: progress.update(s, n, f"{split}: rollout {s // horizon + 1}"))
    out = {"algo": policy if isinstance(policy, str) else getattr(actor, "name", cfg.algo), "split": split,
           "scenes": scenes, "rollouts": rollouts, "closed_loop": bool(closed_loop and trained and policy.model_based)}
    out.update(mean_std(summary_at(result, world, rollouts)))
    out["released"] = mean_std(result.released)  # the shape scores once the pin has lifted off
    if report_at:
        out["at_k"] = {str(k): mean_std(summary_at(result, world, k)) for k in sorted(set(report_at))}
    return out


def evaluate_policy(policy, splits: tuple[Split, ...] = SPLITS, scenes: int = 8,
                    rollouts: int | None = None, seed: int = 0, goal: str | None = None, cfg=None,
                    progress: Progress | None = None, report_at: Sequence[int] = ()) -> dict[str, dict]:
    """``evaluate_split`` for each split: split -> metric -> {mean, std}."""
    return {s: evaluate_split(policy, s, scenes, rollouts, seed, goal, cfg, progress, report_at) for s in splits}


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


def run_inference(policy: Policy, env: DoughEnv, goal: GoalShape, rollouts: int, progress: Progress | None = None,
                  camera=None) -> InferenceResult:
    """The deployment loop on a single-env ``env`` in its current state; the reward counts from here."""
    if env.n_envs != 1:
        raise InputError("run_inference", "env", f"needs a single-env DoughEnv, got {env.n_envs} envs")
    if rollouts < 1:
        raise InputError("run_inference", "rollouts", f"must be >= 1, got {rollouts}")
    trained_particles = sim_config(policy.cfg).n_particles
    if policy.cfg.policy.obs == "particles" and env.cfg.n_particles != trained_particles:
        raise InputError("run_inference", "env", f"{policy.algo} reads every particle: it needs a "
                         f"{trained_particles}-particle sim ({policy.cfg.task.preset} preset), got {env.cfg.n_particles}")
    progress = progress or silent()
    torch.set_num_threads(policy.cfg.threads)
    world = World(env, goal, policy.cfg.policy.obs, cameras=None if camera is None else [camera],
                  occlusion=policy.cfg.task.occlusion)
    horizon = policy.cfg.task.sim_horizon(env.cfg.horizon)
    result = InferenceResult(policy.algo, world.goal_obj[0].numpy().copy())
    actor = AgentPolicy(policy.agent, policy.model_based, policy.algo, record_graphs=True)
    episode = run_episode(world, actor, rollouts, horizon,
                          on_step=lambda s, n: progress.update(s / horizon, rollouts, f"rollout {s // horizon + 1}/{rollouts}"))
    for k, out in enumerate(episode.horizons):
        seg = out.detail
        pred = None if seg.pred_obj is None else seg.pred_obj[:, 0]
        m = {key: float(v[0]) for key, v in summary_at(episode, world, k + 1).items()}
        if pred is not None:
            m["prediction_error_m"] = node_error(pred, seg.obs_obj[1:, 0], seg.obs_ok[1:, 0])
        result.rollouts.append(RolloutRecord(seg.waypoints[:, 0], pred, seg.obs_obj[1:, 0], seg.obs_ok[1:, 0],
                                             seg.obs_obj[0, 0], m))
    return result


def run_planner_inference(planner, env: DoughEnv, goal: GoalShape, rollouts: int, progress: Progress | None = None,
                          on_step=None) -> InferenceResult:
    """``run_inference`` for a planner with the simulator's true state (privileged; ``dgform.task.planners``)
    on a single-env ``env``: the same loop and records (no predicted graphs), the simulated graph
    observed after every step; ``on_step(world)`` sees each step's state (the app draws it live)."""
    if env.n_envs != 1:
        raise InputError("run_planner_inference", "env", f"needs a single-env DoughEnv, got {env.n_envs} envs")
    if rollouts < 1:
        raise InputError("run_planner_inference", "rollouts", f"must be >= 1, got {rollouts}")
    progress = progress or silent()
    world = World(env, goal, "hetero")
    horizon = env.cfg.horizon
    graphs: list[tuple[np.ndarray, np.ndarray]] = []

    def step_done(s: int, n: int) -> None:
        graphs.append(world.observe_graph())
        progress.update(s / horizon, rollouts, f"planner: rollout {s // horizon + 1}/{rollouts}")
        if on_step is not None:
            on_step(world)

    start_obj = world.observe_graph()[0][0]
    episode = run_episode(world, planner, rollouts, horizon, on_step=step_done)
    result = InferenceResult(f"{planner.name} planner (privileged)", world.goal_obj[0].numpy().copy())
    for k, out in enumerate(episode.horizons):
        obj = np.stack([g[0][0] for g in graphs[k * horizon:(k + 1) * horizon]])
        ok = np.array([g[1][0] for g in graphs[k * horizon:(k + 1) * horizon]])
        m = {key: float(v[0]) for key, v in summary_at(episode, world, k + 1).items()}
        result.rollouts.append(RolloutRecord(out.executed[:, 0], None, obj, ok, start_obj, m))
        start_obj = obj[-1]
    return result
