"""The seed and the margin check of every test that asserts that something learned.

Each such test draws its seeds from `SEED` (``MTBRL_TEST_SEED``, 0 by default) and asserts with
`check`, so `make margins` can rerun them over several seeds and print how far each measured
value sits from its bound. `check` appends one JSON line per assertion to ``MTBRL_MARGIN_LOG``
when that is set; the assertion itself is the same either way.
"""

from __future__ import annotations

import json
import os

SEED = int(os.environ.get("MTBRL_TEST_SEED", "0"))


def check(name: str, value: float, bound: float) -> None:
    """Assert ``value < bound`` (a loss or an error that must fall) and record the ratio."""
    ratio = value / bound if bound else float("inf")
    log = os.environ.get("MTBRL_MARGIN_LOG")
    if log:
        with open(log, "a") as f:
            f.write(json.dumps({"test": name, "seed": SEED, "value": float(value),
                                "bound": float(bound), "ratio": float(ratio)}) + "\n")
    assert value < bound, f"{name}: {value:.4g} not below {bound:.4g} (seed {SEED})"


def report(log: str) -> str:
    """A Markdown table of a margin log: per check, the worst (largest) value/bound ratio."""
    rows: dict[str, list[dict]] = {}
    with open(log) as f:
        for line in f:
            r = json.loads(line)
            rows.setdefault(r["test"], []).append(r)
    out = ["| check | seeds | value/bound per seed | worst |", "|---|---|---|---|"]
    for name, rs in rows.items():
        ratios = [r["ratio"] for r in sorted(rs, key=lambda r: r["seed"])]
        out.append(f"| {name} | {len(rs)} | {', '.join(f'{x:.2f}' for x in ratios)} | "
                   f"{max(ratios):.2f} |")
    return "\n".join(out)


if __name__ == "__main__":
    import sys

    print(report(sys.argv[1]))
