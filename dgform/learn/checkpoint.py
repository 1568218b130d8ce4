"""Checkpoints: the training config, network and optimiser state, counters and RNG, written atomically.

``load_policy`` gives what evaluation, inference and the app need: the agent (eval mode) and the
config it was trained with (sim preset, goal, action and feature scaling).

A checkpoint holds only tensors and plain data (the config as a JSON-able dict), and is read with
``torch.load(weights_only=True)``: a file carrying anything else (a pickled object whose loading
would run code) is refused, never executed.
"""

from __future__ import annotations

import io
import math
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from dgform.core import atomic
from dgform.core.errors import InputError
from dgform.learn.networks import Agent, make_agent
from dgform.learn.config import TrainConfig
from dgform.sim.config import SimConfig

FORMAT = "dgform-learn-1"


def sim_config(cfg: TrainConfig, random_scenes: bool | None = None) -> SimConfig:
    """The simulator a run trains (or is evaluated) in."""
    return cfg.task.sim_config(cfg.arch, random_scenes)


def build_agent(cfg: TrainConfig) -> Agent:
    return make_agent(cfg.policy, SimConfig.preset(cfg.task.preset).n_particles, cfg.norm, cfg.task.action)


def save_checkpoint(path: str | Path, cfg: TrainConfig, agent: Agent, optimizer: torch.optim.Optimizer | None,
                    state: dict[str, Any]) -> Path:
    """``state``: iteration, env_steps, alpha, wall_s (plain numbers)."""
    blob = {"format": FORMAT, "config": cfg.to_dict(), "model": agent.state_dict(),
            "optimizer": None if optimizer is None else optimizer.state_dict(),
            "torch_rng": torch.get_rng_state(), "state": dict(state)}
    buf = io.BytesIO()
    torch.save(blob, buf)
    return atomic.write_bytes(path, buf.getvalue())


def read_checkpoint(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "", "checkpoint not found")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:  # weights_only refused an object: its code did not run
        raise InputError(path, "", "refused: holds Python objects besides tensors and plain data "
                                   "(not a DGform checkpoint, or a crafted one)") from None
    except Exception as e:  # truncated or foreign files raise many types
        raise InputError(path, "", f"unreadable checkpoint ({type(e).__name__})") from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise InputError(path, "format", f"not a DGform checkpoint (expected format {FORMAT!r})")
    _check_layout(blob, path)
    return blob


def _check_layout(blob: dict, path: Path) -> None:
    """The entries resuming and loading read, with the types they expect."""
    parts = {"config": dict, "model": dict, "state": dict, "torch_rng": torch.Tensor, "optimizer": (dict, type(None))}
    for key, kind in parts.items():
        if not isinstance(blob.get(key), kind):
            raise InputError(path, key, "missing or of the wrong type")
    if not all(isinstance(v, torch.Tensor) for v in blob["model"].values()):
        raise InputError(path, "model", "expected a dict of tensors")
    if not isinstance(blob["config"].get("algo"), str):
        raise InputError(path, "config.algo", "missing")
    state = blob["state"]
    for key in ("iteration", "env_steps"):
        if type(state.get(key)) is not int or state[key] < 0:
            raise InputError(path, f"state.{key}", f"{str(state.get(key))[:40]!r}; expected a whole number >= 0")
    for key in ("alpha", "wall_s", "tau"):  # tau: None until the demonstrations set it
        v = state.get(key)
        if not (type(v) in (int, float) and math.isfinite(v)) and not (key == "tau" and v is None):
            raise InputError(path, f"state.{key}", f"{str(v)[:40]!r}; expected a finite number")
    rng, current = blob["torch_rng"], torch.get_rng_state()
    try:  # torch checks a generator state only by setting it
        torch.set_rng_state(rng)
    except (RuntimeError, TypeError, ValueError) as e:
        raise InputError(path, "torch_rng", f"not a CPU generator state ({e})") from None
    finally:
        torch.set_rng_state(current)


def check_resume(blob: dict, path: str | Path, cfg: TrainConfig) -> None:
    """What resuming ``cfg`` from ``blob`` loads, loaded here first: a checkpoint that cannot continue this
    run is refused before the run folder is touched."""
    if blob["config"]["algo"] != cfg.algo:
        raise InputError(path, "algo", f"run was trained with {blob['config']['algo']!r}, not {cfg.algo!r}")
    if blob["optimizer"] is None:
        raise InputError(path, "optimizer", "missing; a run resumes with its optimiser state")
    agent = build_agent(cfg)
    try:
        agent.load_state_dict(blob["model"])
    except RuntimeError as e:
        raise InputError(path, "model", f"weights do not match the {cfg.algo} network ({e})") from None
    opt = torch.optim.Adam(agent.parameters())
    try:
        opt.load_state_dict(blob["optimizer"])
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        raise InputError(path, "optimizer", f"not this network's optimiser state ({type(e).__name__}: {e})") from None
    for n, p in enumerate(q for group in opt.param_groups for q in group["params"]):
        st = opt.state.get(p, {})
        moments = [st.get(k) for k in ("exp_avg", "exp_avg_sq") if k in st]
        if any(not isinstance(m, torch.Tensor) or m.shape != p.shape for m in moments) or (
                "step" in st and not (isinstance(st["step"], torch.Tensor) and st["step"].numel() == 1)):
            raise InputError(path, f"optimizer.state.{n}", f"expected moments of shape {list(p.shape)} and a step")


@dataclass
class Policy:
    """A trained policy ready to act: the agent and the config it was trained with."""

    agent: Agent
    cfg: TrainConfig
    state: dict[str, Any]
    path: Path

    @property
    def algo(self) -> str:
        return self.cfg.algo

    @property
    def model_based(self) -> bool:
        return self.cfg.policy.model_based


def load_policy(path: str | Path) -> Policy:
    blob = read_checkpoint(path)
    cfg = TrainConfig.from_stored(blob["config"], str(path))
    agent = build_agent(cfg)
    try:
        agent.load_state_dict(blob["model"])
    except RuntimeError as e:
        raise InputError(path, "model", f"weights do not match the {cfg.algo} network ({e})") from None
    agent.eval()
    return Policy(agent, cfg, blob["state"], Path(path))
