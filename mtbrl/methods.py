"""The stage-2 methods by name, and the one table of what each distillation variant does.

Sec. 5.2's ablations are the full model (Alg. 4) with parts switched off. What a variant switches
is written here once; `algos/distill.py` runs the step this table describes, `pipeline/stage2.py`
loads the reward ensembles only where a variant relabels, the results code names the ablation
of a row from it and the figures take their legend from it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class DistillVariant:
    """One row of the table of variants.

    relabelling: every task's context is relabelled by this task's reward (and next-state)
        ensembles (Alg. 3) and the accepted transitions join its context (Alg. 4 lines 3-13).
    triplet: "relabelled" is Eq. 13 on the relabelled sets, "hardest_pair" the hardest-pair
        mining among candidate contexts of the "no transition relabelling" ablation, None no
        metric loss.
    context: the `DistillConfig` field holding the size of a task's own context set.
    context_sets: the `DistillConfig` field holding how many candidate context sets are drawn
        per task and step (None: one).
    """

    name: str
    label: str
    relabelling: bool
    triplet: Literal["relabelled", "hardest_pair"] | None
    context: Literal["context_size", "full_context_size"]
    context_sets: Literal["nr_contexts"] | None = None

    @property
    def ablation(self) -> str:
        """The results table's `ablation` column: "none" for the full model."""
        return "none" if self.name == "full" else self.name


DISTILL_VARIANTS: dict[str, DistillVariant] = {v.name: v for v in (
    DistillVariant("full", "full model", True, "relabelled", "context_size"),
    DistillVariant("no_relabelling", "no transition relabelling", False, "hardest_pair",
                   "full_context_size", "nr_contexts"),
    DistillVariant("no_triplet", "no triplet loss", True, None, "context_size"),
    DistillVariant("neither", "neither", False, None, "full_context_size"),
)}
DISTILL_METHODS = tuple(DISTILL_VARIANTS)
BASELINES = ("contextual_bcq", "pearl", "single_task_bcq")
METHODS = (*DISTILL_METHODS, *BASELINES)


def ablation_of(method: str) -> str:
    """The `ablation` a run of `method` belongs to ("none" for the full model and baselines)."""
    variant = DISTILL_VARIANTS.get(method)
    return variant.ablation if variant is not None else "none"


def relabels(method: str) -> bool:
    """Whether `method` relabels contexts through the reward ensembles (needs them loaded)."""
    variant = DISTILL_VARIANTS.get(method)
    return variant is not None and variant.relabelling
