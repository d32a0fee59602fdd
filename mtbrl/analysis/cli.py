"""`mtbrl plot RESULTS_DIR`: the paper's figures and Table 10 from a sweep's results folder; the
reference returns (random policy, standing still) it draws are stored there on first use."""

from __future__ import annotations

import argparse
from pathlib import Path

NAMES = ("main_comparison, ablations, quickstart, triplet_margin, reward_ensemble, transfer, "
         "single_task_bcq, runtime")


def add_plot_parser(subparsers) -> argparse.ArgumentParser:
    """Add `plot RESULTS_DIR [--figure NAME] [--out DIR] [--window N]` to `subparsers`."""
    p = subparsers.add_parser("plot", help="the paper's figures (PNG) and Table 10 from results")
    p.add_argument("results_dir", help="a sweep's results folder (results/<experiment>)")
    p.add_argument("--figure", metavar="NAME", help=f"only this figure, one of: {NAMES}")
    p.add_argument("--out", help="output folder (default RESULTS_DIR/figures)")
    p.add_argument("--window", type=_window, default="auto", metavar="N|auto",
                   help="smoothing of the stage-2 curves: a trailing mean over N evaluations "
                        "(0: none; default auto: a tenth of each run's evaluations, at most 30, "
                        "none below 20 evaluations); transfer curves are never smoothed")
    p.add_argument("--exclude-current", action="store_true",
                   help="smooth as the official plots: the mean of the previous N evaluations")
    p.set_defaults(func=cmd_plot)
    return p


def _window(text: str) -> int | str:
    if text == "auto":
        return text
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected 'auto' or a number >= 0, got '{text}'")
    return value


def cmd_plot(args) -> None:
    """With --figure, errors (e.g. MissingRunsError) propagate: `mtbrl.cli.main` prints them as
    one line and exits 2. Without, one line per figure: its path, or why it was skipped; when
    every figure was skipped that is an error too (nothing drawn is not a success)."""
    from mtbrl.analysis.figures import FIGURES, make_figures, plot_figure, runtime
    from mtbrl.errors import ConfigError, DataError

    if args.figure and args.figure not in FIGURES:
        raise ConfigError(f"--figure must be one of {', '.join(FIGURES)}, got '{args.figure}'")
    out = Path(args.out) if args.out else Path(args.results_dir) / "figures"
    smoothing = {"window": args.window or None, "include_current": not args.exclude_current}
    if args.figure == "runtime":
        print(runtime(args.results_dir, out)[0])
    elif args.figure == "single_task_bcq":  # not a learning-curve Spec: make_figures draws it
        made = make_figures(args.results_dir, out, names=[args.figure])
        if args.figure in made.skipped:
            raise DataError(made.skipped[args.figure])
        print(made[args.figure])
    elif args.figure:
        print(plot_figure(args.figure, args.results_dir, out, **smoothing)[0])
    else:
        made = make_figures(args.results_dir, out, **smoothing)
        for name in FIGURES:
            print(f"{name}: {made[name]}" if name in made
                  else f"{name}: skipped: {made.skipped[name]}")
        if not any(name != "runtime" for name in made):  # Table 10 alone is no figure
            raise DataError(f"{args.results_dir}: no figure could be drawn from these results "
                            "(why each was skipped is above)")
