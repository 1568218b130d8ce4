"""Collecting one short horizon of experience: model-based (DGform) or step by step (PPO baselines).

Model-based (paper Section III-C): from one observation at the start of the horizon the model
alternately generates the next manipulator nodes (policy) and object nodes (transition Tr) for H
steps, with no observation in between; the simulator then executes the predicted waypoints one by one
and returns the actual rewards and states. The PPO states of such a horizon are the model's own
predicted graphs, the states the policy actually acted on.

Step by step (all baselines): observe, act, step, for each of the H steps.

Either way the observed graph after every step can be recorded: it is the supervision target of
L_dyn during training and the "simulated" graph the app compares with the prediction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from dgform.graph.batch import Obs
from dgform.learn.networks import Agent
from dgform.sim.config import PinConfig
from dgform.sim.pin import executed_handle_poses
from dgform.task.actions import handles_from_action
from dgform.task.episode import HorizonOutcome
from dgform.task.world import World
from dgform.core.timing import section


@dataclass
class Imagined:
    """The model's rollout from one observation: H steps of B envs, time-major."""

    obs: list[Obs]
    """The graphs the policy acted on at each step (the first is the observation)."""
    actions: torch.Tensor  # [H,B,6]
    logp: torch.Tensor  # [H,B]
    values: torch.Tensor  # [H,B]
    waypoints: torch.Tensor  # [H,B,2,7] executed next handle poses
    pred_obj: torch.Tensor  # [H,B,9,4] predicted object graph after each step


def next_handles(manip: torch.Tensor, action: torch.Tensor, agent: Agent, pin: PinConfig) -> torch.Tensor:
    """Handle poses [B,2,7] the pin reaches under ``action`` from ``manip``: the commanded poses
    passed through the simulator's own executed-pose function (rigid pin, no slip, per-step limits)."""
    cmd = handles_from_action(manip, action, agent.action_cfg)
    done = executed_handle_poses(manip.double().cpu().numpy(), cmd[..., :3].double().cpu().numpy(), pin)
    return torch.as_tensor(done, dtype=manip.dtype, device=manip.device)


@torch.no_grad()
@section("learner")
def imagine(agent: Agent, obs0: Obs, horizon: int, pin: PinConfig, deterministic: bool = False) -> Imagined:
    """pi and Tr alternately from ``obs0`` for ``horizon`` steps (paper Eq. 5a-5b), on executed poses."""
    obs, states, acts, logps, vals, wps, preds = obs0, [], [], [], [], [], []
    for _ in range(horizon):
        a, logp, _, v = agent.act(obs, deterministic=deterministic)
        nxt = next_handles(obs.manip, a, agent, pin)
        pred = agent.transition(obs.obj, obs.manip, nxt)
        states.append(obs)
        acts.append(a), logps.append(logp), vals.append(v), wps.append(nxt), preds.append(pred)
        obs = obs.with_graph(pred, nxt)
    return Imagined(states, torch.stack(acts), torch.stack(logps), torch.stack(vals), torch.stack(wps),
                    torch.stack(preds))


@dataclass
class Segment:
    """One short horizon of B envs (time-major [H,B,...]) ready for PPO, plus what happened."""

    obs: Obs  # H*B states acted on
    actions: torch.Tensor  # [H,B,6]
    logp: torch.Tensor  # [H,B]
    values: torch.Tensor  # [H,B]
    rewards: np.ndarray  # [H,B] per-step rewards (``World.step``)
    waypoints: np.ndarray  # [H,B,2,7]
    handles: np.ndarray  # [H+1,B,2,7] actual handle poses before and after each step
    obs_obj: np.ndarray | None  # [H+1,B,9,4] observed graphs (held where extraction failed)
    obs_ok: np.ndarray | None  # [H+1,B]
    pred_obj: np.ndarray | None  # [H,B,9,4] model-based prediction after each step
    metrics: dict[str, np.ndarray]  # at the end of the horizon


def collect(agent: Agent, world: World, horizon: int, model_based: bool, deterministic: bool = False,
            record_graphs: bool = True, on_step=None) -> Segment:
    """Run one short horizon in ``world``; ``record_graphs`` observes the object graph after each step.
    Observations move to the agent's device once per step; the returned tensors live there."""
    device = agent.log_std.device
    def observe(need_obs: bool):
        """(obs or None, graph, ok): one render serves the observation and the dynamics target."""
        if need_obs and record_graphs:
            o, _, g, ok = world.observe_with_target()
            return o.to(device), g, ok
        if need_obs:
            return world.observe()[0].to(device), None, None
        return (None, *world.observe_graph()) if record_graphs else (None, None, None)

    obs, g, ok = observe(True)
    handles, graphs, oks, rewards = [world.env.handle_poses()], [g], [ok], []
    states, acts, logps, vals, wps = [], [], [], [], []
    pin = world.env.cfg.pin
    imagined = imagine(agent, obs, horizon, pin, deterministic) if model_based else None
    metrics: dict[str, np.ndarray] = {}
    for t in range(horizon):
        if imagined is not None:
            target = imagined.waypoints[t]
        else:
            with torch.no_grad(), section("learner"):
                a, logp, _, v = agent.act(obs, deterministic=deterministic)
                target = next_handles(obs.manip, a, agent, pin)
            states.append(obs), acts.append(a), logps.append(logp), vals.append(v), wps.append(target)
        r, metrics = world.step(target[..., :3].cpu().numpy())
        rewards.append(r)
        handles.append(world.env.handle_poses())
        obs, g, ok = observe(imagined is None and t + 1 < horizon)
        graphs.append(g), oks.append(ok)
        if on_step is not None:
            on_step(t + 1, horizon)
    if imagined is not None:
        states, actions, logp, values = imagined.obs, imagined.actions, imagined.logp, imagined.values
        waypoints, pred = imagined.waypoints.cpu().numpy(), imagined.pred_obj.cpu().numpy()
    else:
        actions, logp, values = torch.stack(acts), torch.stack(logps), torch.stack(vals)
        waypoints, pred = torch.stack(wps).cpu().numpy(), None
    return Segment(Obs.stack(states), actions, logp, values, np.stack(rewards), waypoints, np.stack(handles),
                   np.stack(graphs) if record_graphs else None, np.stack(oks) if record_graphs else None,
                   pred, metrics)


@dataclass
class AgentPolicy:
    """A trained agent as a task policy (``dgform.task.episode``): its batched form is ``collect``'s
    horizon (model-based or step by step), the segment kept as the detail."""

    agent: Agent
    model_based: bool
    name: str
    record_graphs: bool = False
    deterministic: bool = True
    """Act on the means (evaluation, deployment) or sample (training)."""

    def act(self, world: World, step: int) -> np.ndarray:
        obs = world.observe()[0].to(self.agent.log_std.device)
        with torch.no_grad():
            a = self.agent.act(obs, deterministic=self.deterministic)[0]
        return next_handles(obs.manip, a, self.agent, world.env.cfg.pin)[..., :3].cpu().numpy()

    def run_horizon(self, world: World, horizon: int, step0: int, on_step=None) -> HorizonOutcome:
        seg = collect(self.agent, world, horizon, self.model_based, deterministic=self.deterministic,
                      record_graphs=self.record_graphs, on_step=on_step)
        return HorizonOutcome(seg.rewards, seg.handles[1:], seg.metrics, detail=seg)
