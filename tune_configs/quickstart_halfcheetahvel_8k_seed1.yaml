# Issue 15: a second stage-2 seed on the data and teachers of quickstart_halfcheetahvel_8k.yaml
# (run it with the same --root after that one: stages 0-1 are reused), for the full model and
# `neither` side by side on one core each. On the EPYC's data (2026-12-23; docs/benchmarks.md,
# "Every distribution end to end") the full model led `neither` at 9 of 10 evaluations but not
# over 10 draws of its last one, and z at the prior mean beat both.
experiment: quickstart_halfcheetahvel_8k_seed1
description: a second stage-2 seed of quickstart_halfcheetahvel_8k (full and neither) on its data
base: quickstart_halfcheetahvel_8k.yaml  # data, teachers, settings and scheduling
seeds: [1]
grid:
  method: {grid_search: [full, neither]}
