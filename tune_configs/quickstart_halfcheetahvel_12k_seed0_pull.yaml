# Issue 15: quickstart_halfcheetahvel_12k_seed0.yaml (data seed 0, 12,000 stage-2 steps: its
# stages 0-1 are reused) with Eq. 13's anchor-positive term alone (distill.triplet_form: pull,
# not the paper's), as quickstart_halfcheetahvel_12k_data_seed2_pull.yaml on data seed 2 (see
# there). The full model at stage-2 seeds 0 and 1, one core each, beside the KL-hinge runs of
# quickstart_halfcheetahvel_12k_seed0.yaml and ..._12k_seed1.yaml on the same data.
# On the EPYC (2026-12-25, 70.2 min with its stages 0-1 rerun): last evaluations -648.3 and
# -483.4 (the hinge's -534.4 and -734.1), over 5 draws -648.1 and -528.6 (-509.3; -580.9 over 10);
# z at the prior mean -953.6 and -654.0: level with the hinge, not the default (docs/benchmarks.md).
experiment: quickstart_halfcheetahvel_12k_seed0_pull
description: the full model of quickstart_halfcheetahvel_12k_seed0 with the anchor-positive triplet term alone, seeds 0 and 1
base: quickstart_halfcheetahvel_12k_seed0.yaml  # data seed 0, 12K steps, scheduling
set:
  distill.triplet_form: pull
grid:
  method: {grid_search: [full]}
seeds: [0, 1]
