"""Bi-RP's relative motion fitted on demonstration datasets: the one function the app's Robot panel,
``dgform plan --demos`` and ``dgform deploy`` call.

The datasets are the ones imitation learns from (``dgform.demos.dataset.usable_demos``: readable, not
rejected); each of their rollouts, cut to the dataset's trim, is one demonstrated handle trajectory.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from dgform.demos.dataset import Demo, trimmed_rollouts, usable_demos
from dgform.core.errors import InputError
from dgform.robot.planning.relative import RelativeModel, fit_relative_model

MIN_ROLLOUT_FRAMES = 2
"""A rollout shorter than this has no relative motion to fit (``fit_relative_model`` needs T >= 2)."""


class DemoRelativeModel(NamedTuple):
    model: RelativeModel
    rollouts: int
    """Demonstrated rollouts the model was fitted on."""
    name: str
    """What the plan's relative reference is, for summaries: ``Bi-RP from N demonstrated rollouts in DIR``."""


def demonstrated_handles(demos: list[Demo]) -> list[np.ndarray]:
    """Handle poses [T, 2, 7] of every rollout inside its demonstration's trim."""
    return [np.asarray(d.graph.manip)[a:b] for d in demos for a, b in trimmed_rollouts(d)
            if b - a >= MIN_ROLLOUT_FRAMES]


def relative_model_from_demos(root: str | Path) -> DemoRelativeModel:
    """Bi-RP's relative-motion GMM from the demonstration datasets in folder ``root``; an InputError
    naming ``root`` when it holds none to fit on (the caller may plan with the rigid pin instead)."""
    rollouts = demonstrated_handles(usable_demos(root))
    if not rollouts:
        raise InputError(root, "", "no demonstrated rollouts to fit Bi-RP on (*.mcap datasets, not rejected, with a "
                                   f"rollout of at least {MIN_ROLLOUT_FRAMES} frames inside the trim)")
    return DemoRelativeModel(fit_relative_model(rollouts), len(rollouts),
                             f"Bi-RP from {len(rollouts)} demonstrated rollouts in {root}")
