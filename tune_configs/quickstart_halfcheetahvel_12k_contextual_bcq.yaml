# Issue 15: Contextual BCQ at 12,000 stage-2 steps, stage-2 seed 0, on the data and teachers of
# quickstart_halfcheetahvel_8k.yaml (run it with the same --root after that one), the comparison
# the 12K runs of the full model and `neither` (quickstart_halfcheetahvel_12k_seed0.yaml) lacked.
# One trial on both cores (cpus_per_worker, from quickstart_halfcheetahvel_8k.yaml).
experiment: quickstart_halfcheetahvel_12k_contextual_bcq
description: Contextual BCQ, stage-2 seed 0, at 12,000 stage-2 steps on the data of quickstart_halfcheetahvel_8k
base: quickstart_halfcheetahvel_12k_seed0.yaml  # data, teachers, seed 0, 12K steps, scheduling
grid:
  method: contextual_bcq
