"""`mtbrl` on the command line: one subcommand per stage, plus sweeps, status, plots, quickstart."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from mtbrl.errors import MtbrlError

DEFAULT_ROOT = "."


def _root(args) -> Path:
    return Path(args.root or os.environ.get("MTBRL_HOME") or DEFAULT_ROOT).absolute()


def _stage_config(args):
    from mtbrl.config import load_preset

    top = {"seed": args.seed, "data_seed": args.data_seed}
    if getattr(args, "method", None):
        top["method"] = args.method
    cfg = load_preset(args.preset, args.distribution, **top)
    if getattr(args, "set", None):
        cfg = cfg.replace(dict(_parse_override(s) for s in args.set), where="--set")
    return cfg


def _parse_override(text: str):
    import yaml

    from mtbrl.errors import ConfigError

    if "=" not in text:
        raise ConfigError(f"--set expects key=value (e.g. distill.margin=4.0), got '{text}'")
    key, value = text.split("=", 1)
    return key.strip(), yaml.safe_load(value)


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
    out = Path(args.out).absolute() if args.out else collection_dir(_root(args), cfg)
    run_collection(cfg, out, address=args.address)


def cmd_teachers(args) -> None:
    from mtbrl.pipeline.stages import ensure_stages

    ensure_stages(_stage_config(args), _root(args), evaluate=args.evaluate, address=args.address)


def run_dir_for(root: Path, cfg) -> Path:
    """One folder per (distribution, method, seed, config): rerunning the command resumes it."""
    digest = cfg.section_hash("distribution", "method", "seed", "data_seed", "collect", "teachers",
                              "distill", "contextual_bcq", "pearl", "stage2", "evaluation")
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
    ident = results.identity(cfg, "manual", run_dir.name + "-transfer")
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
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except MtbrlError as exc:
        print(f"mtbrl: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mtbrl: interrupted; rerun the same command to continue", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
