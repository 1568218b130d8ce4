"""Training DGform and the PPO baselines, top to bottom (CleanRL ``ppo_continuous_action.py`` style).

One iteration = one PPO update on ``ppo.episodes_per_update`` episodes in each of B envs. An episode is
a fresh scene, camera and goal (train seeds) and K short horizons of H steps:
  1. collect each horizon: model-based (DGform: predict H waypoints from one observation, then execute
     them) or step by step (baselines); the pin is reset over the dough after every horizon;
  2. advantages by GAE over the whole episode (K x H steps: values bootstrap across the pin resets,
     the episode's end is terminal);
  3. ``epochs`` x ``minibatches`` gradient steps on L_clip + c1 L_vf + c2 L_dyn - c3 S (+ w L_imi);
  4. DGform-il: one dual-ascent step on alpha;
  5. checkpoint (atomic), one metrics line, progress.

A run directory holds config.json, metrics.jsonl (one line per iteration) and checkpoint.pt; with
``resume`` it continues from the checkpoint's iteration up to ``iterations``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from dgform.core import atomic
from dgform.core.errors import InputError
from dgform.graph.batch import Obs
from dgform.learn import losses, tensorboard_log
from dgform.learn.checkpoint import build_agent, read_checkpoint, save_checkpoint, sim_config
from dgform.learn.config import TrainConfig
from dgform.learn.imitation import DemoSampler, demo_log_prob, load_demos
from dgform.learn.features import norm_obj
from dgform.learn.dagger import LabelledPolicy, PlannerLabels
from dgform.learn.rollout import AgentPolicy, Segment
from dgform.core.progress import Progress, silent
from dgform.sim.env import DoughEnv
from dgform.task.actions import ACTION_DIM
from dgform.task.episode import run_episode
from dgform.task.splits import SplitDraw, draw_train
from dgform.task.world import World
from dgform.core.timing import section

CONFIG, METRICS, CHECKPOINT = "config.json", "metrics.jsonl", "checkpoint.pt"


@dataclass
class TrainResult:
    algo: str
    iterations: int
    env_steps: int
    wall_s: float
    final_reward: float
    final_iou: float
    final_binary_iou: float
    alpha: float | None
    checkpoint: str | None
    metrics: list[dict]


def episode_draw(cfg: TrainConfig, episode: int) -> SplitDraw:
    """The train scenes, cameras and goals of one training episode, a function of the run's seed and
    the episode's number, so a resumed run draws what it would have."""
    start = (cfg.seed * 100_003 + episode * cfg.envs) % (1 << 29)
    return draw_train(cfg.task, cfg.envs, start, np.random.default_rng([cfg.seed, episode, 0xCA3]))


def _dyn_targets(seg: Segment, norm, device):
    """Observed transitions (graph_t, handles_t, handles_t+1) -> graph_t+1 (normalised), valid mask."""
    H, B = seg.rewards.shape

    def flat(a: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(a.reshape(H * B, *a.shape[2:]), dtype=torch.float32, device=device)

    ok = torch.as_tensor((seg.obs_ok[:H] & seg.obs_ok[1:]).reshape(-1), device=device)
    return (flat(seg.obs_obj[:H]), flat(seg.handles[:H]), flat(seg.handles[1:]),
            norm_obj(flat(seg.obs_obj[1:]), norm), ok)


@dataclass
class Batch:
    """One update's experience, flattened episode-major: (episode, step, env)."""

    obs: Obs
    actions: torch.Tensor
    logp: torch.Tensor
    adv: torch.Tensor
    returns: torch.Tensor
    dyn: tuple | None


def collect_episode(agent, world: World, cfg: TrainConfig, horizon: int, on_step,
                    teacher: PlannerLabels | None = None) -> tuple[list[Segment], dict]:
    """One training episode (``run_episode``: K short horizons, the pin reset after each) of the
    agent's sampled actions in the current scenes; with a ``teacher``, DAgger labels its states."""
    policy = AgentPolicy(agent, cfg.policy.model_based, cfg.algo, record_graphs=agent.has_dynamics,
                         deterministic=False)
    result = run_episode(world, policy if teacher is None else LabelledPolicy(policy, teacher), cfg.task.horizons,
                         horizon, on_step=on_step)
    end, scores = result.end, result.per_horizon[-1]
    summary = {"return": result.returns, "paper_reward": result.paper_returns[-1],
               "binary_iou_start": result.start["binary_iou"], "shape_iou_start": result.start["shape_iou"],
               **{k: end[k] for k in ("binary_iou", "iou", "sdf", "density")},
               **{k: scores[k] for k in ("shape_iou", "normalized_iou", "footprint_iou")}}
    return [h.detail for h in result.horizons], summary


@section("learner")
def _episode_batch(segs: list[Segment], p, norm, with_dyn: bool) -> Batch:
    """GAE over one episode's K x H steps (on the learner's device); the last step is terminal."""
    values = torch.cat([s.values for s in segs])
    rewards = torch.as_tensor(np.concatenate([s.rewards for s in segs]), dtype=torch.float32, device=values.device)
    dones = torch.zeros_like(rewards)
    dones[-1] = 1.0
    adv, returns = losses.gae(rewards, values, dones, torch.zeros_like(rewards[0]), p.gamma, p.gae_lambda)
    dyn = None
    if with_dyn:
        parts = [_dyn_targets(s, norm, values.device) for s in segs]
        dyn = tuple(torch.cat(x) for x in zip(*parts))
    return Batch(Obs.stack([s.obs for s in segs]), torch.cat([s.actions for s in segs]).reshape(-1, ACTION_DIM),
                 torch.cat([s.logp for s in segs]).reshape(-1), adv.reshape(-1), returns.reshape(-1), dyn)


def _concat(batches: list[Batch]) -> Batch:
    dyn = None if batches[0].dyn is None else tuple(torch.cat(x) for x in zip(*(b.dyn for b in batches)))
    return Batch(Obs.stack([b.obs for b in batches]), *(torch.cat([getattr(b, f) for b in batches])
                 for f in ("actions", "logp", "adv", "returns")), dyn)


def _open_run(out: Path | None, cfg: TrainConfig, resume: bool) -> dict | None:
    """Prepare the run directory; the checkpoint to resume from, if any."""
    if out is None:
        return None
    ckpt = out / CHECKPOINT
    atomic.remove_stale_temps(ckpt)  # a checkpoint write the process was killed in
    if resume and not ckpt.exists():
        raise InputError(out, "", "no checkpoint to resume from; train without --resume to start this run")
    if ckpt.exists():
        if not resume:
            raise InputError(out, "", "run folder already has a checkpoint; pass --resume to continue it "
                                      "or choose another --out")
        blob = read_checkpoint(ckpt)
        if blob["config"]["algo"] != cfg.algo:
            raise InputError(ckpt, "algo", f"run was trained with {blob['config']['algo']!r}, not {cfg.algo!r}")
        atomic.write_json(out / CONFIG, cfg.to_dict())  # e.g. more iterations than first asked for
        return blob
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_json(out / CONFIG, cfg.to_dict())
    atomic.write_text(out / METRICS, "")
    return None


def _metrics_upto(path: Path, iteration: int) -> list[dict]:
    """Metrics lines of iterations < ``iteration`` (lines past the checkpoint are dropped on resume, and so
    is a last line cut short by a crash)."""
    lines = path.read_text(errors="replace").splitlines() if path.exists() else []
    rows = []
    for n, line in enumerate(lines, 1):
        try:
            row = json.loads(line) if line.strip() else None
        except json.JSONDecodeError:
            if n == len(lines):
                break
            raise InputError(path, f"line {n}", "not a JSON metrics row") from None
        if row is not None:
            if not isinstance(row, dict) or not isinstance(row.get("iteration"), int):
                raise InputError(path, f"line {n}", "expected a metrics row with an integer iteration")
            rows.append(row)
    rows = [r for r in rows if r["iteration"] < iteration]
    atomic.write_text(path, "".join(json.dumps(r, sort_keys=True) + "\n" for r in rows))
    return rows


LOSS_TERMS = ("clip", "value", "dyn", "entropy", "imi", "kl")


@section("learner")
def ppo_update(agent, opt: torch.optim.Optimizer, b: Batch, cfg: TrainConfig, demos: DemoSampler | None,
               weight: float) -> dict[str, float]:
    """``epochs`` x ``minibatches`` gradient steps on one update's batch; the mean of each loss term
    (read back once at the end, so a GPU is not made to wait at every minibatch)."""
    p = cfg.ppo
    n = len(b.logp)
    mb = max(1, n // p.minibatches)
    sums: dict[str, list[torch.Tensor]] = {k: [] for k in LOSS_TERMS}
    for _ in range(p.epochs):
        order = torch.randperm(n, device=b.logp.device)
        for s in range(0, n, mb):
            i = order[s:s + mb]
            _, logp, ent, value = agent.act(b.obs[i], b.actions[i])
            a = b.adv[i]
            if p.norm_adv and len(i) > 1:
                a = (a - a.mean()) / (a.std() + 1e-8)
            l_clip = losses.ppo_clip_loss(logp, b.logp[i], a, p.clip)
            l_vf = losses.value_loss(value, b.returns[i])
            zero = l_clip.new_zeros(())
            l_dyn = zero
            if b.dyn is not None:
                obj, m0, m1, target, ok = (x[i] for x in b.dyn)
                l_dyn = losses.dynamics_loss(norm_obj(agent.transition(obj, m0, m1), cfg.norm), target, ok)
            l_imi = zero
            if demos is not None:
                l_imi = losses.imitation_loss(demo_log_prob(agent, *demos.sample()))
            terms = losses.total_loss(l_clip, l_vf, l_dyn, ent.mean(), l_imi, p.vf_coef, p.dyn_coef,
                                      p.ent_coef, weight)
            opt.zero_grad()
            terms.total.backward()
            torch.nn.utils.clip_grad_norm_(agent.parameters(), p.max_grad_norm)
            opt.step()
            with torch.no_grad():
                kl = ((logp - b.logp[i]).exp() - 1 - (logp - b.logp[i])).mean()
            for k, v in zip(LOSS_TERMS, (l_clip, l_vf, l_dyn, ent.mean(), l_imi, kl)):
                sums[k].append(v.detach())
    return {k: float(torch.stack(v).mean()) for k, v in sums.items()}


def learner_device(name: str) -> torch.device:
    """The torch device ``name``, refused with a clear message where this machine has none."""
    if name.startswith("cuda"):
        if not torch.cuda.is_available():
            raise InputError("--device", name, "this machine's torch has no CUDA device (use --device cpu)")
        index = int(name[5:] or 0) if ":" in name else 0
        if index >= torch.cuda.device_count():
            raise InputError("--device", name, f"only {torch.cuda.device_count()} CUDA device(s) here")
    return torch.device(name)


def train(cfg: TrainConfig, progress: Progress | None = None, on_metrics: Callable[[dict], None] | None = None,
          out: str | Path | None = None, resume: bool = False) -> TrainResult:
    """Run (or, with ``resume``, continue) training; ``on_metrics`` gets each iteration's metrics row.

    Without ``out`` nothing is written (the app may keep runs in memory). ``progress`` may cancel
    between steps: the run folder then holds the last completed iteration, ready to resume.
    """
    progress = progress or silent()
    out = Path(out) if out is not None else None
    device = learner_device(cfg.device)  # before the run folder is touched
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    blob = _open_run(out, cfg, resume)

    # ---- task, agent, optimiser
    sim = sim_config(cfg)
    world = World(DoughEnv(sim, cfg.envs, seed=0), episode_draw(cfg, 0).goals, cfg.policy.obs, occlusion=cfg.task.occlusion)
    horizon = cfg.task.sim_horizon(sim.horizon)
    agent = build_agent(cfg).to(device)
    opt = torch.optim.Adam(agent.parameters(), lr=cfg.ppo.learning_rate, eps=1e-5)
    imitation = cfg.policy.imitation
    demos = DemoSampler.from_demos(load_demos(cfg.demos if cfg.demos else "demos"), cfg.imitation.batch_size, cfg.seed,
                        cfg.task.action, device) if imitation != "off" else None
    tau = cfg.imitation.tau
    if tau is None and demos is not None:
        tau = demos.threshold(agent, cfg.imitation.tau_fraction)
    state = {"iteration": 0, "env_steps": 0, "alpha": cfg.imitation.alpha_init, "wall_s": 0.0, "tau": tau}
    history: list[dict] = []
    if blob is not None:
        agent.load_state_dict(blob["model"])
        opt.load_state_dict(blob["optimizer"])
        torch.set_rng_state(blob["torch_rng"])
        state.update(blob["state"])
        tau = state["tau"]
        history = _metrics_upto(out / METRICS, state["iteration"])
    p = cfg.ppo
    E = p.episodes_per_update
    t_start = time.perf_counter() - state["wall_s"]
    board = tensorboard_log.open_board(out, history)  # OUT/tensorboard/, beside metrics.jsonl

    teacher = PlannerLabels(cfg.dagger, cfg.task.action, cfg.seed) if cfg.dagger.labels_per_update else None
    if teacher is not None and history:
        teacher.resume(history[-1])

    for it in range(state["iteration"], cfg.iterations):
        # ---- 1. collect E episodes of K short horizons in every env (DAgger: the teacher labels some states)
        batches, summaries = [], []
        if teacher is not None:
            teacher.start_update()
        for e in range(E):
            episode_draw(cfg, it * E + e).reset(world)
            segs, summary = collect_episode(agent, world, cfg, horizon, lambda s, n, e=e: progress.update(
                it + (e + s / n) / E, cfg.iterations, f"iteration {it + 1}"), teacher)
            batches.append(_episode_batch(segs, p, cfg.norm, agent.has_dynamics))
            summaries.append(summary)
        b = _concat(batches)
        if teacher is not None and teacher.actions:
            demos.add(Obs.stack(teacher.obs), torch.cat(teacher.actions))

        # ---- 2./3. PPO epochs over minibatches
        weight = cfg.imitation.weight if imitation == "fixed" else state["alpha"]
        sums = ppo_update(agent, opt, b, cfg, demos, weight)

        # ---- 4. dual ascent on the Lagrange multiplier
        if imitation == "lagrange":
            state["alpha"] = losses.dual_ascent(state["alpha"], sums["imi"], tau,
                                                cfg.imitation.alpha_lr, cfg.imitation.alpha_decay,
                                                cfg.imitation.alpha_min)

        # ---- 5. bookkeeping
        state["iteration"] = it + 1
        state["env_steps"] += horizon * cfg.task.horizons * cfg.envs * E
        state["wall_s"] = time.perf_counter() - t_start
        ep = {k: np.concatenate([sm[k] for sm in summaries]) for k in summaries[0]}
        row = {"iteration": it, "env_steps": state["env_steps"], "wall_s": state["wall_s"],
               "reward": float(ep["return"].mean()), "paper_reward": float(ep["paper_reward"].mean()),
               "binary_iou": float(ep["binary_iou"].mean()),
               "shape_iou": float(ep["shape_iou"].mean()), "normalized_iou": float(ep["normalized_iou"].mean()),
               "footprint_iou": float(ep["footprint_iou"].mean()),
               "dagger_labels": teacher.labelled if teacher is not None else None,
               "planner_sim_steps": teacher.planner.cost.sim_steps if teacher is not None else None,
               "binary_iou_gain": float((ep["binary_iou"] - ep["binary_iou_start"]).mean()),
               "iou": float(ep["iou"].mean()), "sdf": float(ep["sdf"].mean()), "density": float(ep["density"].mean()),
               "alpha": state["alpha"] if imitation == "lagrange" else (weight if imitation == "fixed" else None),
               "tau": tau if imitation == "lagrange" else None, "action_std": float(agent.log_std.detach().exp().mean()),
               **{f"loss_{k}": v for k, v in sums.items() if k != "kl"}, "approx_kl": sums["kl"],
               **tensorboard_log.ppo_diagnostics(agent, b, p.clip)}
        history.append(row)
        if out is not None:  # a metrics row past the checkpoint is dropped when resuming
            atomic.append_jsonl(out / METRICS, row)
            board.add_row(row)
            save_checkpoint(out / CHECKPOINT, cfg, agent, opt, state)
        if on_metrics is not None:
            on_metrics(row)
        progress.update(it + 1, cfg.iterations, f"iteration {it + 1}: reward {row['reward']:.3g}, "
                                                f"binary IoU {row['binary_iou']:.3f}")
    if board is not None:
        board.close()

    last = history[-1] if history else {}
    return TrainResult(cfg.algo, state["iteration"], state["env_steps"], state["wall_s"],
                       float(last.get("reward", float("nan"))), float(last.get("iou", float("nan"))),
                       float(last.get("binary_iou", float("nan"))),
                       state["alpha"] if imitation == "lagrange" else None,
                       str(out / CHECKPOINT) if out is not None else None, history)
