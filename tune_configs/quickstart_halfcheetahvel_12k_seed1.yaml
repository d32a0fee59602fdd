# Issue 15: stage-2 seed 1 of quickstart_halfcheetahvel_8k_seed1.yaml at 12,000 stage-2 steps
# instead of 8,000 (run it with the same --root after quickstart_halfcheetahvel_8k.yaml: its data
# and teachers are reused). At 8,000 steps the student's decoder still stood on one training task
# (task 6, g 1.01) and the test tasks nearest it stood too (docs/benchmarks.md); at 4,000 it stood
# on four: do more steps remove the last one, and does the full model then lead over draws?
# On the EPYC's data (2026-12-24): it leads `neither` by 175 over 10 draws (-580.9 vs -755.5) and
# z at the prior mean by 337, though the decoder's failure moved from task 6 to task 7.
experiment: quickstart_halfcheetahvel_12k_seed1
description: stage-2 seed 1 of quickstart_halfcheetahvel_8k (full and neither) at 12,000 stage-2 steps
base: quickstart_halfcheetahvel_8k_seed1.yaml  # data, teachers, seed, methods and scheduling
set:
  stage2.epochs: 120
  stage2.eval_every: 12
