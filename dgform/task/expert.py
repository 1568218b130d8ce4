"""A demonstrator whose every decision can be read off the observation: the stand-in for a human.

Imitation learns a map from what the policy observes (the dough's 9-node graph, the two handles, the
goal's graph) to an action. The scripted stroke of ``dgform.sim.scripted`` decides where to roll from
its step index, which no observation shows, so an imitator can only learn its average (docs/results/il_scripted.md:
"Demonstrations of the scripted stroke make DGform-il worse"). This one decides from the graph alone,
as a person rolling dough does:

* **where to roll**: toward the boundary node (ahead of the pin or behind it) that needs it most: the
  dough there stands highest above the goal's thickness and falls shortest of the goal's outline.
  Rolling flattens what the pin passes and spreads the outline there, so once the pin has been over
  it another node, usually across, needs it more and the pin turns back by itself: a back-and-forth
  stroke with no clock;
* **how far**: one step's reach, but the pin's centre stays ``margin_m`` inside the outline ahead;
* **how low**: down at the pin's per-step height limit to the goal's thickness (its centre node's
  height);
* **which way it faces**: as it is (turning the pin toward the direction that lacks most scored lower:
  binary IoU 0.301 vs 0.345 on the held-out split ``all``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dgform.graph.batch import Obs
from dgform.graph.contour import NODE_ANGLES_DEG
from dgform.sim.config import PinConfig
from dgform.sim.pin import pin_axis, pin_from_handles, roll_direction


@dataclass(frozen=True)
class ExpertConfig:
    deficit_weight: float = 0.3
    """How much a missing outline (m) counts beside excess height (m) when choosing where to roll."""
    margin_m: float = 0.03
    """The pin's centre stays this far inside the dough's outline ahead."""


def _outward() -> np.ndarray:
    """[8,2] unit vectors of the boundary nodes' half-lines (board frame)."""
    a = np.deg2rad(np.asarray(NODE_ANGLES_DEG, dtype=np.float64))
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


def expert_targets(obs: Obs, pin: PinConfig, cfg: ExpertConfig = ExpertConfig()) -> np.ndarray:
    """Next handle targets [B,2,3] from observations of B envs (graphs, handles and goals only)."""
    obj = obs.obj.detach().cpu().numpy().astype(np.float64)
    goal = obs.goal.detach().cpu().numpy().astype(np.float64)
    centre, yaw = pin_from_handles(obs.manip.detach().cpu().numpy())
    u = _outward()
    thickness = goal[:, 0, 2]
    excess = np.maximum(obj[:, 1:, 2] - thickness[:, None], 0.0)  # [B,8] height still to press away
    deficit = np.maximum(np.einsum("bkd,kd->bk", goal[:, 1:, :2] - obj[:, 1:, :2], u), 0.0)
    need = excess + cfg.deficit_weight * deficit

    n = roll_direction(yaw)[:, :2]
    along = np.einsum("bkd,bd->bk", obj[:, 1:, :2] - centre[:, None, :2], n)  # nodes ahead (+) / behind (-)
    # roll toward the single node that needs it most among those not under the pin yet; it keeps that
    # aim until the pin has pressed it (its need drops), then the next one, usually across, takes over
    reachable = np.abs(along) > cfg.margin_m
    aim = np.argmax(np.where(reachable, need, -np.inf), axis=1)
    aim_along = np.take_along_axis(along, aim[:, None], axis=1)[:, 0]
    sign = np.sign(aim_along)
    room = np.where(sign > 0, along.max(axis=1), -along.min(axis=1)) - cfg.margin_m
    step = np.clip(room, 0.0, pin.max_roll * pin.radius_m) * reachable.any(1)

    target = centre.copy()
    target[:, :2] += (sign * step)[:, None] * n
    target[:, 2] = np.maximum(centre[:, 2] - pin.max_dz_m, thickness + pin.radius_m)
    off = pin.half_length_m * pin_axis(yaw)
    return np.stack([target - off, target + off], axis=1)
