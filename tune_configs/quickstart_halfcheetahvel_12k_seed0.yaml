# Issue 15: stage-2 seed 0 of quickstart_halfcheetahvel_8k.yaml at 12,000 stage-2 steps instead of
# 8,000 (run it with the same --root after that one: its data and teachers are reused), for the
# full model and `neither` side by side on one core each: the seed the 8K run missed the bar on,
# at the length that met it on seed 1 (quickstart_halfcheetahvel_12k_seed1.yaml).
experiment: quickstart_halfcheetahvel_12k_seed0
description: stage-2 seed 0 of quickstart_halfcheetahvel_8k (full and neither) at 12,000 stage-2 steps
base: quickstart_halfcheetahvel_12k_seed1.yaml  # data, teachers, 12K steps, methods, scheduling
seeds: [0]
