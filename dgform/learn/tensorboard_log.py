"""TensorBoard event files beside ``metrics.jsonl``, so ``tensorboard --logdir runs`` shows a run's
curves where RL users look for them (reward, IoU, losses, alpha, approx_kl, clip fraction, explained
variance), against env steps.

``metrics.jsonl`` stays the record the project reads (plots, resume, the app); the events are a copy
of each row. On resume the events are written again from the rows the checkpoint kept, into one
fresh file: events past the checkpoint go with the rows past it. (TensorBoard's own ``purge_step``
depends on the order of the event files' names, which a resumed run started within the same second
as the last one does not keep.)
"""

from __future__ import annotations

import math
from pathlib import Path

import torch

TAGS = {
    "reward": "rollout/reward", "paper_reward": "rollout/paper_reward", "binary_iou": "rollout/binary_iou",
    "binary_iou_gain": "rollout/binary_iou_gain", "iou": "rollout/iou", "sdf": "rollout/sdf",
    "density": "rollout/density",
    "loss_clip": "loss/clip", "loss_value": "loss/value", "loss_dyn": "loss/dynamics", "loss_entropy": "loss/entropy",
    "loss_imi": "loss/imitation",
    "alpha": "train/alpha", "tau": "train/tau", "approx_kl": "train/approx_kl", "clip_fraction": "train/clip_fraction",
    "explained_variance": "train/explained_variance", "action_std": "train/action_std", "wall_s": "time/wall_s",
}
"""metrics.jsonl key -> TensorBoard tag (grouped the way SB3 and CleanRL group theirs)."""


@torch.no_grad()
def ppo_diagnostics(agent, batch, clip: float) -> dict[str, float | None]:
    """Two PPO health figures of one update, from its batch:

    - ``clip_fraction``: share of the batch whose probability ratio new/old policy lies outside
      [1 - clip, 1 + clip] once the update's epochs are done (how far the update pushed the policy);
    - ``explained_variance``: 1 - Var(returns - values) / Var(returns) of the rollout's value
      predictions (values = returns - advantages under GAE); 1 is perfect, <= 0 no better than a constant.
    """
    _, logp, _, _ = agent.act(batch.obs, batch.actions)
    ratio = (logp - batch.logp).exp()
    clipped = float(((ratio - 1.0).abs() > clip).float().mean())
    var = float(batch.returns.var()) if batch.returns.numel() > 1 else 0.0
    explained = 1.0 - float(batch.adv.var()) / var if var > 0 else None  # JSON has no NaN
    return {"clip_fraction": clipped, "explained_variance": explained}


class RunBoard:
    """The TensorBoard writer of one run folder (``FOLDER/tensorboard/``)."""

    SUBDIR = "tensorboard"

    def __init__(self, folder: str | Path, kept_rows: list[dict] = ()):
        from torch.utils.tensorboard import SummaryWriter

        # a fresh run also drops the events of an earlier attempt killed before its first checkpoint
        logdir = Path(folder) / self.SUBDIR
        for old in logdir.glob("events.out.tfevents.*"):
            old.unlink()
        self.writer = SummaryWriter(str(logdir))
        for row in kept_rows:
            self.add_row(row)

    def add_row(self, row: dict) -> None:
        """Every known numeric entry of a metrics row at its ``env_steps``; flushed, so a reader (or a
        killed run) sees it at once."""
        step = int(row["env_steps"])
        for key, tag in TAGS.items():
            v = row.get(key)
            if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
                self.writer.add_scalar(tag, float(v), step)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()

    def __del__(self) -> None:  # a run that stopped with an exception still closes its file
        try:
            self.writer.close()
        except Exception:
            pass


def open_board(folder: str | Path | None, kept_rows: list[dict] = ()) -> RunBoard | None:
    """A run folder's board holding the ``kept_rows`` so far, or None for a run kept in memory (no folder)."""
    return RunBoard(folder, kept_rows) if folder is not None else None
