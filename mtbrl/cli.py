"""`mtbrl` on the command line: one subcommand per stage, plus sweeps, status, plots, quickstart."""

from __future__ import annotations

import argparse
import logging
import os
import shlex
import sys
from pathlib import Path

from mtbrl.cli_logs import quiet_tune
from mtbrl.errors import Interrupted, MtbrlError, one_line, root_cause

INTERRUPTED_EXIT = 130  # as a shell reports a process ended by SIGINT

DEFAULT_ROOT = "."


def _root(args) -> Path:
    return Path(args.root or os.environ.get("MTBRL_HOME") or DEFAULT_ROOT).absolute()


def _stage_config(args):
    from mtbrl.config import load_preset

    top = {"seed": args.seed, "data_seed": args.data_seed}
    if getattr(args, "method", None):
        top["method"] = args.method
    return apply_sets(load_preset(args.preset, args.distribution, **top), getattr(args, "set", None))


def apply_sets(cfg, sets):
    """`cfg` with the `--set KEY=VALUE` strings `sets` applied (none: `cfg` itself); a bad one
    raises a ConfigError naming it. What every command and bench/ script that takes --set uses."""
    if not sets:
        return cfg
    return cfg.replace(dict(parse_override(s) for s in sets), where="--set")


def parse_override(text: str):
    import yaml

    from mtbrl.config import yaml_error
    from mtbrl.errors import ConfigError

    if "=" not in text:
        raise ConfigError(f"--set expects key=value (e.g. distill.margin=4.0), got '{text}'")
    key, value = text.split("=", 1)
    try:
        return key.strip(), yaml.safe_load(value)
    except yaml.YAMLError as exc:
        raise yaml_error(f"--set {key.strip()}", exc) from None


def cmd_envs(args) -> None:
    from mtbrl.envs import describe_distributions

    rows = describe_distributions()
    header = f"{'distribution':<16}{'obs':>5}{'act':>5}{'horizon':>9}  {'differs in':<10}{'train':>7}{'test':>6}{'ood':>5}"
    print(header)
    print("-" * len(header))
    for r in rows:
        print(f"{r['name']:<16}{r['obs_dim']:>5}{r['act_dim']:>5}{r['horizon']:>9}  "
              f"{r['differs_in']:<10}{r['n_train']:>7}{r['n_test']:>6}{r['n_ood']:>5}")


def cmd_collect(args) -> None:
    from mtbrl.pipeline.collect import collection_dir, run_collection

    cfg = _stage_config(args)
    out = Path(args.out).absolute() if args.out else collection_dir(_root(args), cfg, args.split)
    run_collection(cfg, out, address=args.address, split=args.split)


def cmd_teachers(args) -> None:
    from mtbrl.pipeline.stages import ensure_stages

    ensure_stages(_stage_config(args), _root(args), evaluate=args.evaluate, address=args.address)


def run_dir_for(root: Path, cfg) -> Path:
    """One folder per (distribution, method, seed, config): rerunning the command resumes it."""
    digest = cfg.section_hash("distribution", "method", "seed", "data_seed", "env", "collect",
                              "teachers", "distill", "contextual_bcq", "pearl", "stage2", "evaluation")
    return root / "runs" / cfg.distribution / f"{cfg.method}-seed{cfg.seed}-{digest}"


def cmd_distill(args) -> None:
    from mtbrl.pipeline.stages import ensure_stages
    from mtbrl.pipeline.train_job import run_stage2

    cfg = _stage_config(args)
    if args.workers is not None:
        cfg = cfg.replace({"stage2.num_workers": args.workers})
    root = _root(args)
    stages = ensure_stages(cfg, root, address=args.address)
    run_dir = run_dir_for(root, cfg)
    rows = run_stage2(cfg, root, run_dir, stages, in_process=args.in_process)
    evaluated = [r for r in rows if r["task_index"] >= 0]
    last = max((r["epoch"] for r in evaluated), default=None)
    final = [r for r in evaluated if r["epoch"] == last]
    if final:
        first = sum(r["first_episode_return"] for r in final) / len(final)
        print(f"{cfg.method} on {cfg.distribution}: mean test return {final[0]['mean_return']:.1f} "
              f"over {len(final)} test tasks (episode 1: {first:.1f}); results in "
              f"{run_dir / 'metrics.parquet'}")


def cmd_transfer(args) -> None:
    from mtbrl.pipeline import results
    from mtbrl.pipeline.stages import ensure_stages
    from mtbrl.pipeline.train_job import load_policy, run_stage2
    from mtbrl.pipeline.transfer_job import run_transfer

    cfg = _stage_config(args)
    root = _root(args)
    stages = ensure_stages(cfg, root, address=args.address)
    run_dir = run_dir_for(root, cfg)
    run_stage2(cfg, root, run_dir, stages, in_process=True)  # the policy to transfer (resumes/reuses)
    ident = results.identity(cfg, "manual", run_dir.name + "-transfer",
                             stage_times=(stages.stage0_s, stages.stage1_s))
    rows = run_transfer(cfg, load_policy(run_dir), run_dir / "transfer.parquet", ident,
                        address=args.address)
    last = max(r["env_steps"] for r in rows)
    for method in cfg.transfer.methods:
        final = [r["return"] for r in rows if r["method"] == method and r["env_steps"] == last]
        print(f"transfer {method}: mean return {sum(final) / len(final):.1f} after {last} env steps "
              f"over {len(final)} test tasks")
    print(f"learning curves in {run_dir / 'transfer.parquet'}")


def cmd_sweep(args) -> None:
    from mtbrl.pipeline.sweep import run_sweep

    run_sweep(args.file, _root(args), resume=args.resume, address=args.address, storage=args.storage)


def cmd_resume(args) -> None:
    from mtbrl.pipeline.sweep import resume_sweep

    resume_sweep(args.dir, address=args.address)


def cmd_status(args) -> None:
    from mtbrl.pipeline.status import print_status

    print_status(args.dir, top=args.top)


def cmd_quickstart(args) -> None:
    from mtbrl.pipeline.quickstart import run_quickstart

    run_quickstart(_root(args), args.sweep, address=args.address, distribution=args.distribution)


def cmd_evaluate(args) -> None:
    import numpy as np

    from mtbrl.algos.evaluate import PriorMeanPolicy
    from mtbrl.config import load_yaml
    from mtbrl.errors import ArtifactError, ConfigError
    from mtbrl.pipeline.eval_queue import evaluation_seed
    from mtbrl.pipeline.runtime import ensure_ray
    from mtbrl.pipeline.stage2 import draw_seeds, start_evaluation
    from mtbrl.pipeline.train_job import POLICY_FILE, load_policy

    if args.draws < 1:
        raise ConfigError(f"--draws: expected a positive number of protocol draws, got {args.draws}")
    run_dir = Path(args.run_dir)
    missing = [name for name in ("config.yaml", POLICY_FILE) if not (run_dir / name).is_file()]
    if missing:
        raise ArtifactError(f"{run_dir}: not a finished run folder (no {' or '.join(missing)}); "
                            "give one of runs/<distribution>/<run> that `mtbrl distill` finished")
    cfg = load_yaml(run_dir / "config.yaml")
    if args.split:
        cfg = cfg.replace({"evaluation.split": args.split})
    policy = load_policy(run_dir)
    if args.prior_mean:
        policy = PriorMeanPolicy(policy)
    # by default the seed of the run's evaluation after its last epoch: the run's own final
    # returns, and with --prior-mean the quickstart table's "z at the prior mean" row
    seed = evaluation_seed(cfg, cfg.stage2.epochs - 1) if args.seed is None else args.seed
    ensure_ray(args.address)
    label = f"{cfg.method}{' (z = prior mean)' if args.prior_mean else ''}"
    seeds = draw_seeds(seed, args.draws, cfg.evaluation.episodes)
    pending = [start_evaluation(policy, cfg, seed=s) for s in seeds]  # every draw at once
    means = []
    for draw, (draw_seed, evaluation) in enumerate(zip(seeds, pending)):
        evals = evaluation.result()
        means.append(float(np.mean([e.reported_return for e in evals])))
        first = [e.episode_returns[0] for e in evals]
        print(f"{label} on {len(evals)} {cfg.evaluation.split} tasks of {cfg.distribution}: "
              f"return {means[-1]:.1f} (episodes {cfg.evaluation.report_from}-"
              f"{cfg.evaluation.episodes}), episode 1 {np.mean(first):.1f}; seed {draw_seed}"
              + (" (the run's last evaluation's)" if args.seed is None and draw == 0 else ""))
    if args.draws > 1:
        print(f"{label}: return {np.mean(means):.1f} +- {np.std(means, ddof=1):.1f} "
              f"(mean and std over {args.draws} draws of the protocol, seeds "
              f"{', '.join(map(str, seeds))})")


def cmd_export_minari(args) -> None:
    from mtbrl.data.minari_io import export_minari

    print(f"Minari dataset written to {export_minari(args.file, args.dataset_id, args.data_path)}")


def cmd_import_minari(args) -> None:
    import json

    from mtbrl.data.minari_io import import_minari

    task = json.loads(args.task) if args.task else None
    meta = import_minari(args.dataset, args.out, args.distribution, task=task,
                         task_index=args.task_index, data_path=args.data_path)
    print(f"{args.out}: {meta['n_transitions']} transitions of {meta['distribution']} "
          f"from {meta.get('source')}")


def _add_stage_args(p: argparse.ArgumentParser, method: bool = False) -> None:
    p.add_argument("--distribution", "-d", default="HalfCheetahVel")
    p.add_argument("--preset", "-p", default="quickstart", choices=["tiny", "quickstart", "paper"])
    p.add_argument("--seed", type=int, default=0, help="stage-2 seed")
    p.add_argument("--data-seed", type=int, default=0, help="seed of stages 0-1")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a config value, e.g. --set distill.margin=4.0")
    p.add_argument("--root", help="workspace folder (default $MTBRL_HOME or .)")
    p.add_argument("--address", help="Ray cluster address (default $RAY_ADDRESS, else a local cluster)")
    if method:
        from mtbrl.config import METHODS

        p.add_argument("--method", "-m", default="full", choices=list(METHODS))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mtbrl", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("envs", help="list the task distributions").set_defaults(func=cmd_envs)
    p = sub.add_parser("collect", help="stage 0: SAC data collection per task (Ray)")
    _add_stage_args(p)
    p.add_argument("--out", help="output folder (default: content-addressed under the workspace)")
    p.add_argument("--split", choices=("train", "test", "ood"), default="train",
                   help="whose tasks: the training tasks (stage 0), or the test or OOD tasks "
                        "(data for diagnostics, in a folder of its own)")
    p.set_defaults(func=cmd_collect)
    p = sub.add_parser("teachers", help="stage 1: BCQ teachers and ensembles per task (Ray)")
    _add_stage_args(p)
    p.add_argument("--evaluate", action="store_true",
                   help="roll out each teacher on its own task and report its return")
    p.set_defaults(func=cmd_teachers)
    p = sub.add_parser("distill", help="stage 2: the multi-task policy (or a baseline) as a Ray Train job")
    _add_stage_args(p, method=True)
    p.add_argument("--workers", type=int, help="Train workers (default: the preset's stage2.num_workers)")
    p.add_argument("--in-process", action="store_true", help="one worker, without a Ray Train job")
    p.set_defaults(func=cmd_distill)
    p = sub.add_parser("transfer", help="SAC on unseen tasks initialised by the multi-task policy "
                                        "(Alg. 8-9) vs SAC from scratch and the SAC variant")
    _add_stage_args(p, method=True)
    p.set_defaults(func=cmd_transfer)
    p = sub.add_parser("sweep", help="run an experiment of the paper from a tune_configs/*.yaml file")
    p.add_argument("file")
    p.add_argument("--resume", action="store_true", help="continue an interrupted sweep")
    p.add_argument("--root", help="workspace folder (default $MTBRL_HOME or .)")
    p.add_argument("--address", help="Ray cluster address (default $RAY_ADDRESS, else a local cluster)")
    p.add_argument("--storage", help="Tune storage: an absolute path or a URI (s3://, file://)")
    p.set_defaults(func=cmd_sweep)
    p = sub.add_parser("resume", help="continue the sweep whose results folder is DIR")
    p.add_argument("dir")
    p.add_argument("--address")
    p.set_defaults(func=cmd_resume)
    p = sub.add_parser("status", help="trial counts by state and the best trials of a sweep")
    p.add_argument("dir")
    p.add_argument("--top", type=int, default=5)
    p.set_defaults(func=cmd_status)
    p = sub.add_parser("evaluate", help="Alg. 5 on the test (or train/ood) tasks for a finished run")
    p.add_argument("run_dir")
    p.add_argument("--split", choices=["train", "test", "ood"])
    p.add_argument("--prior-mean", action="store_true", help="hold z at the prior mean (no inference)")
    p.add_argument("--seed", type=int, help="the episodes' seed (default: the run's last "
                   "evaluation's, so that its own final returns come back)")
    p.add_argument("--draws", type=int, default=1,
                   help="repeat the protocol this many times, each from its own episode seeds "
                   "(from --seed on), and print the mean and std: is a lead more than noise?")
    p.add_argument("--address")
    p.set_defaults(func=cmd_evaluate)
    p = sub.add_parser("export-minari", help="write a task batch file as a Minari dataset")
    p.add_argument("file")
    p.add_argument("dataset_id", help="Minari id, e.g. mtbrl/halfcheetahvel-task0-v0")
    p.add_argument("--data-path", help="Minari root (default $MINARI_DATASETS_PATH)")
    p.set_defaults(func=cmd_export_minari)
    p = sub.add_parser("import-minari", help="read a Minari dataset into a task batch file")
    p.add_argument("dataset", help="a Minari dataset id or folder")
    p.add_argument("out")
    p.add_argument("--distribution", "-d", required=True)
    p.add_argument("--task", help="the task as JSON (default: the dataset's own, if it has one)")
    p.add_argument("--task-index", type=int, default=0)
    p.add_argument("--data-path")
    p.set_defaults(func=cmd_import_minari)
    from mtbrl.analysis.cli import add_plot_parser

    add_plot_parser(sub)
    p = sub.add_parser("quickstart", help="one distribution end to end (tune_configs/quickstart.yaml: "
                                          "UmazeGoal-M): data, teachers, the full model and two "
                                          "comparisons, figures, a final table")
    p.add_argument("--sweep", default="tune_configs/quickstart.yaml")
    p.add_argument("--distribution", "-d", help="run the quickstart sweep on this distribution "
                                                "instead (results/quickstart-NAME)")
    p.add_argument("--root", help="workspace folder (default $MTBRL_HOME or .)")
    p.add_argument("--address", help="Ray cluster address (default: a local cluster)")
    p.set_defaults(func=cmd_quickstart)
    return parser


def resume_hint(args, argv: list[str]) -> str:
    """What to type to continue after an interrupt: every command resumes where it stopped."""
    if args.command == "sweep":
        again = ["mtbrl", "sweep", args.file, "--root", str(_root(args)), "--resume"]
        again += [x for opt in ("address", "storage") if getattr(args, opt)
                  for x in (f"--{opt}", getattr(args, opt))]
        return "continue the sweep with: " + shlex.join(again)
    if args.command == "resume":
        again = ["mtbrl", "resume", args.dir] + (["--address", args.address] if args.address else [])
        return "continue the sweep with: " + shlex.join(again)
    again = "mtbrl " + shlex.join(argv)
    if args.command in ("collect", "teachers", "distill", "transfer", "quickstart"):
        return f"rerun `{again}` to continue from what was finished and checkpointed"
    return f"nothing was left half-written; rerun `{again}`"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    quiet_tune()
    try:
        args.func(args)
    except KeyboardInterrupt:
        print(f"mtbrl: interrupted; {resume_hint(args, argv)}", file=sys.stderr)
        _leave_ray()
        return INTERRUPTED_EXIT
    except Interrupted as exc:
        print(f"mtbrl: interrupted ({one_line(exc)}); {resume_hint(args, argv)}", file=sys.stderr)
        _leave_ray()
        return INTERRUPTED_EXIT
    except Exception as exc:  # noqa: BLE001 - bad input and storage failures: one line
        message = _user_error(exc)
        if message is None:
            raise
        print(f"mtbrl: error: {message}", file=sys.stderr)
        return 2
    return 0


def entry() -> None:
    """The `mtbrl` command. An interrupted run ends with `os._exit` once its output is flushed and
    Ray is left: the interpreter's finalisation, with the interrupted calls' threads still live,
    can crash (a CI run saw exit -11 after the "interrupted" line), and nothing it would do is
    needed: every file was written to a temporary name and renamed, logging is shut down here.
    Where Ray could not be left, Ray's own exit handler must still stop what it started: then
    the interpreter exits as usual."""
    try:
        code = main()
    except KeyboardInterrupt:  # a second Ctrl-C while the first one was being handled
        code = INTERRUPTED_EXIT
    if code == INTERRUPTED_EXIT and _connected_ray() is None:
        logging.shutdown()
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):  # a closed or broken pipe: nothing left to say
                pass
        os._exit(code)
    sys.exit(code)


def _leave_ray() -> None:
    """Disconnect from Ray before the interpreter exits after Ctrl-C, rather than in its
    finalisation (see `entry`)."""
    sys.stderr.flush()
    try:
        ray = _connected_ray()
        if ray is not None:
            ray.shutdown()
    except Exception as exc:  # noqa: BLE001 - the run is stopped either way: still exit 130
        print(f"mtbrl: note: disconnecting from Ray after Ctrl-C failed ({one_line(exc)})",
              file=sys.stderr)


def _connected_ray():
    """The Ray module where this process is connected to a cluster, else None (never imports it)."""
    ray = sys.modules.get("ray")
    return ray if ray is not None and ray.is_initialized() else None


def _user_error(exc: BaseException) -> str | None:
    """One line for an error of the input or the environment (also when raised inside a Ray
    task or trial); None for anything else, a bug, whose traceback the user should see."""
    from mtbrl.fileio import STORAGE_ERRNOS

    root = root_cause(exc)
    if isinstance(root, MtbrlError):
        return one_line(root)
    if isinstance(root, OSError) and root.errno in STORAGE_ERRNOS:
        where = f"{root.filename}: " if root.filename else ""
        return f"{where}{root.strerror or root}"
    return None


if __name__ == "__main__":
    entry()
