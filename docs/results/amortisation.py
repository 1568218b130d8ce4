"""The amortisation figure of docs/results/teacher_student.md: what the learned policy costs per step
beside the planner it learned from, and how much of the planner's progress to the goal it keeps.

    python docs/results/amortisation.py --bench BENCH.json --table TABLE.json \
        --planner-normalized 0.539 --out static/results/teacher_student/amortisation.png

BENCH.json: ``dgform bench plan --presets quick --checkpoint P --json`` (the planner's and the policy's
``ms_per_step`` on the same scenes, one run). TABLE.json: ``dgform experiment``'s table (normalised
IoU after K = 10 on split ``all``). ``--planner-normalized``: the planner's own normalised IoU there
(``dgform solve``, docs/results/planners.md).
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
    ap.add_argument("--bench", type=Path, required=True)
    ap.add_argument("--table", type=Path, required=True)
    ap.add_argument("--planner-normalized", type=float, required=True)
    ap.add_argument("--split", default="all")
    ap.add_argument("--k", default="10")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    bench, table = json.loads(args.bench.read_text()), json.loads(args.table.read_text())

    fig, (cost, share) = plt.subplots(1, 2, figsize=(12, 4.5))
    names = ["planner (CEM, privileged)" if r["planner"] == "cem" else r["planner"] for r in bench["rows"]]
    ms = [r["ms_per_step"] for r in bench["rows"]]
    cost.barh(names, ms, color=["tab:blue" if n.startswith("policy:") else "tab:red" for n in names])
    cost.set_xscale("log")
    cost.set_xlabel("thinking time per executed step and scene (ms, log)")
    cost.set_title(f"cost per step (same scenes; policy {bench['policy_speedup_per_step']:.0f}x faster)")
    for y, v in enumerate(ms):
        cost.text(v, y, f" {v:.3g} ms", va="center")

    rows = {label: per_split[args.split]["at_k"][args.k]["normalized_iou"]
            for label, per_split in table.items()
            if args.k in per_split[args.split].get("at_k", {}) and "untrained" not in label}
    labels = ["planner (CEM, privileged)", *sorted(rows, key=lambda m: rows[m]["mean"], reverse=True)]
    means = [args.planner_normalized, *(rows[m]["mean"] for m in labels[1:])]
    stds = [0.0, *(rows[m]["std"] for m in labels[1:])]
    share.barh(labels, means, xerr=stds, color=["tab:red", *["tab:blue"] * (len(labels) - 1)])
    share.invert_yaxis()
    share.set_xlabel(f"normalised IoU after K = {args.k} rollouts, split {args.split}")
    share.set_title("progress to the goal kept (share of the planner's)")
    for y, v in enumerate(means):
        share.text(max(v, 0.0), y, f" {v:.3f} ({v / args.planner_normalized:.2f})", va="center")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=90)


if __name__ == "__main__":
    main()
