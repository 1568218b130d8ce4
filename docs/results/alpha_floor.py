"""Continue an experiment's runs with a floor under the Lagrange multiplier (``ImitationConfig.alpha_min``)
and evaluate them as the experiment does: does keeping imitation on let the students go on improving?

    python docs/results/alpha_floor.py --runs exp/k48/runs --methods dgform-il --alpha-min 0.5 \
        --iterations 30 --out exp/floor --splits all

Each run folder is copied to ``--out/runs`` and trained on from its checkpoint (Ray tasks of one CPU,
a local Ray by default) with the floor and the new iteration count, everything else as it was trained;
``--out/results.json`` holds each run's evaluation (split -> metric -> {mean, std}, ``at_k``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
from pathlib import Path

import ray

from dgform.learn.config import TrainConfig
from dgform.learn.experiment import RunSpec, execute


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, required=True)
    ap.add_argument("--methods", nargs="+", required=True)
    ap.add_argument("--alpha-min", type=float, required=True)
    ap.add_argument("--iterations", type=int, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--splits", nargs="+", default=["initial", "camera", "goal", "all"])
    ap.add_argument("--scenes", type=int, default=8)
    args = ap.parse_args()
    specs = []
    for src in sorted(args.runs.iterdir()):
        method, seed = src.name.rsplit("-s", 1)
        if method not in args.methods:
            continue
        folder = args.out / "runs" / src.name
        if not folder.exists():
            shutil.copytree(src, folder)
        cfg = TrainConfig.from_dict(json.loads((src / "config.json").read_text()))
        cfg = dataclasses.replace(cfg, iterations=args.iterations,
                                  imitation=dataclasses.replace(cfg.imitation, alpha_min=args.alpha_min))
        specs.append(RunSpec("train", method, int(seed), str(folder), cfg.to_dict()))
    ray.init(include_dashboard=False, log_to_driver=False, configure_logging=False)
    task = ray.remote(num_cpus=1, max_retries=0)(execute)
    results = ray.get([task.remote(s, tuple(args.splits), args.scenes) for s in specs])
    out = {Path(s.folder).name: r for s, r in zip(specs, results)}
    (args.out / "results.json").write_text(json.dumps(out, indent=1))
    for name, r in out.items():
        print(name, {split: round(v["shape_iou"]["mean"], 3) for split, v in r.items()})


if __name__ == "__main__":
    main()
