"""`mtbrl` on the command line: one subcommand per stage, plus sweeps, status, plots, quickstart."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from mtbrl.errors import MtbrlError

DEFAULT_ROOT = "runs"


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


def _add_stage_args(p: argparse.ArgumentParser, method: bool = False) -> None:
    p.add_argument("--distribution", "-d", default="HalfCheetahVel")
    p.add_argument("--preset", "-p", default="quickstart", choices=["tiny", "quickstart", "paper"])
    p.add_argument("--seed", type=int, default=0, help="stage-2 seed")
    p.add_argument("--data-seed", type=int, default=0, help="seed of stages 0-1")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a config value, e.g. --set distill.margin=4.0")
    p.add_argument("--root", help="workspace folder (default $MTBRL_HOME or ./runs)")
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
