"""Results analysis: load results tables, aggregate learning curves over seeds, draw the
paper's figures (Fig. 4, 6, 11, 12, 13, appendix G) and Table 10. Imports neither Ray nor Torch's trainers;
the submodules load on first use, so `mtbrl --help` stays fast."""

from __future__ import annotations

import importlib

_EXPORTS = {
    "load": ("load_results", "load_trials"),
    "aggregate": ("learning_curves", "per_seed", "runtime_table", "smooth", "t_quantile",
                  "to_markdown", "transfer_curves", "write_runtime"),
    "figures": ("FIGURES", "MissingRunsError", "ablations", "figure_curves", "figure_tasks",
                "main_comparison",
                "make_figures",
                "plot_figure", "reward_ensemble", "runtime", "transfer", "triplet_margin"),
    "single_task": ("plot_single_task", "single_task_table"),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}
__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module 'mtbrl.analysis' has no attribute '{name}'")
    return getattr(importlib.import_module(f"mtbrl.analysis.{_WHERE[name]}"), name)
