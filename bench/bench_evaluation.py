"""What the stage-2 evaluation cadence costs: one intermediate (cheap) and one full evaluation
(Alg. 5 through `stage2.evaluate_policy`, one Ray task per test task) on the quickstart preset,
with the full model's students (untrained weights: the cost per step does not depend on them;
`--method` is not offered because the baselines' policies need trained artifacts).

Prints the evaluated epochs of the preset, the seconds of each evaluation after a warm-up that
starts Ray's workers, and what the whole cadence costs per trial against the full protocol at
the same epochs.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from mtbrl.algos.policy import Students  # noqa: E402
from mtbrl.config import load_preset  # noqa: E402
from mtbrl.envs import get_distribution  # noqa: E402
from mtbrl.pipeline.runtime import ensure_ray  # noqa: E402
from mtbrl.pipeline.stage2 import evaluate_policy, evaluation_protocol  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--distribution", default="HalfCheetahVel")
    parser.add_argument("--cpus", type=int, default=2, help="Ray's CPUs (default 2)")
    args = parser.parse_args()
    cfg = load_preset("quickstart", args.distribution)
    spec = get_distribution(cfg.distribution)
    torch.manual_seed(0)
    policy = Students(spec.obs_dim, spec.act_dim, spec.max_action, cfg.distill,
                      phi=cfg.teachers.bcq.phi)
    ensure_ray(num_cpus=args.cpus)
    epochs = cfg.stage2.epochs
    plan = {e: evaluation_protocol(cfg, e, epochs) for e in range(epochs)}
    evaluated = [e for e, p in plan.items() if p is not None]
    print(f"evaluated epochs: {evaluated}")
    cheap, full = plan[evaluated[0]], plan[epochs - 1]
    start = time.time()
    evaluate_policy(policy, cfg, 0, protocol=dataclasses.replace(cheap, episodes=1,
                                                                 report_from=1, horizon=10))
    print(f"warm-up (Ray workers start): {time.time() - start:.1f} s")
    seconds = {}
    for name, protocol in (("cheap", cheap), ("full", full)):
        start = time.time()
        out = evaluate_policy(policy, cfg, 0, protocol=protocol)
        seconds[name] = time.time() - start
        print(f"{name}: {protocol.episodes} episodes (reported {protocol.report_from}-"
              f"{protocol.episodes}) on {len(out)} tasks: {seconds[name]:.1f} s", flush=True)
    n = len(evaluated)
    total = (n - 1) * seconds["cheap"] + seconds["full"]
    print(f"per trial: {n} evaluations, {total:.0f} s ({seconds['cheap'] / seconds['full']:.2f} "
          f"of a full one each before the last); the full protocol at every one: "
          f"{n * seconds['full']:.0f} s")


if __name__ == "__main__":
    main()
