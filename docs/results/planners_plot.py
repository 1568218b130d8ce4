"""The per-rollout figure of docs/results/planners.md: shape IoU after each of K = 10 rollouts on the
8 held-out ``all`` scenes, for every ``dgform solve --json`` output given (``iou_per_horizon``).

    python docs/results/planners_plot.py --out docs/results/planners/shape_iou_per_rollout.png \
        "CEM lookahead 2=docs/results/planners/cem_release_l2_k10.json" ...
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("runs", nargs="+", help="LABEL=SOLVE.json")
    args = ap.parse_args()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for item in args.runs:
        label, path = item.split("=", 1)
        data = json.loads(Path(path).read_text())
        ious = [data["start_shape_iou"], *data["iou_per_horizon"]]
        line = ax.plot(range(len(ious)), ious, marker="o", ms=3, label=label)[0]
        if "shape_iou_released" in data:  # the last rollout's dough once the pin has lifted off
            ax.plot([len(ious) - 1], [data["shape_iou_released"]], marker="x", ms=8, color=line.get_color())
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_xlabel("rollouts K")
    ax.set_ylabel("shape IoU (1 = the goal's shape)")
    ax.set_ylim(0.2, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, title="x: after the pin lifts off", title_fontsize=8)
    ax.set_title("Planners with the true state, 8 held-out scenes (split all, quick)")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)


if __name__ == "__main__":
    main()
