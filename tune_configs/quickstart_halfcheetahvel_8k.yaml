# Issue 15: HalfCheetahVel end to end with the two stage-2 changes that put its full model ahead
# of `neither` and of z at the prior mean on each of 3 data seeds (tune_configs/quickstart_8k.yaml,
# measured trial by trial on 2026-12-18; docs/benchmarks.md, "Stage 2 at 8,000 steps on 3 data
# seeds"): reward ensembles of 64-64 at lr 1e-3 for 5K steps (they relabel about 3x more
# accurately than the preset's 64-wide ones) and 8,000 stage-2 steps (at the preset's 4,000 the
# students still stand on 4 of the 10 training tasks). One data seed, one command, scheduled as
# `make quickstart` is: the full model and `neither` side by side on one core each, then
# Contextual BCQ on two. The rest is the quickstart preset (60K SAC steps, 30K BCQ steps).
# Its clean-clone run on the EPYC (2026-12-23; docs/benchmarks.md, "Every distribution end to end")
# had the full model only level with `neither` on that CPU's data; on that data, stage-2 seed 1
# at 12,000 steps beats it (quickstart_halfcheetahvel_12k_seed1.yaml, 2026-12-24).
experiment: quickstart_halfcheetahvel_8k
description: HalfCheetahVel end to end on the quickstart preset with 64-64 reward ensembles and 8,000 stage-2 steps
base: quickstart_8k.yaml  # its distribution, preset, settings (`set:`) and grid
data_seeds: [0]
children_per_trial: 0
cpus_per_worker: {contextual_bcq: 2}
