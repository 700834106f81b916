#!/usr/bin/env python3
"""The command line's own cost: the default `forestcl render` warm, as a user runs it, and
any landscape command of bench_scale.py, this checkout against a baseline checkout side by
side in one run.

    python scripts/bench_startup.py [--baseline CHECKOUT] [--rounds 5] [--cases import,default]

Cases (each run in a fresh child process, `python -m forestcl` with the checkout on PYTHONPATH):
  import     `import forestcl.app.cli`: what every command imports before it starts
  default    `forestcl render -b -o forest.png`: the README's first picture
  1k-unique, 1k, 100k, 100k-land   bench_scale.py's commands (`-b` too)
"Warm": each checkout runs each case once before the rounds, so its kernel binaries are in the
OpenCL cache, its files in the OS's cache and its bytecode compiled (into a temporary
PYTHONPYCACHEPREFIX, as an installed package has its .pyc files; the checkouts are not written
to). The rounds then alternate the checkouts, a case at a time. Reported per checkout: the
median wall and CPU seconds (user and system of all the child's threads) with their range, the
peak RSS, the median of each `-b` stage and of the wall time outside them (the start, imports
and exit: what the stages do not time), and this checkout's medians over the baseline's; and
whether every run's picture is the same bytes (and, for `default`, docs/forest.png's).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import statistics
import sys
import tempfile
from pathlib import Path

from bench_scale import COMMANDS, STAGES, run_child, stage_times

HERE = Path(__file__).resolve().parents[1]
CASES = ("import", "default", *COMMANDS)
# The stages that add up to a render (blas and tlas build are parts of the acceleration build):
# the rest of its wall time is the command's own start and end.
WHOLE = ("growth", "mesh", "acceleration build", "kernel build", "render", "save")


def argv_of(case: str, out: Path) -> list[str]:
    if case == "import":
        return [sys.executable, "-c", "import forestcl.app.cli"]
    flags = [] if case == "default" else COMMANDS[case]
    return [sys.executable, "-m", "forestcl", "render", *flags, "-b", "-o", str(out)]


def env_of(checkout: Path, cache: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    return {**env, "PYTHONPATH": str(checkout), "PYTHONPYCACHEPREFIX": str(cache)}


def digest(path: Path) -> str | None:
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.exists() else None


def run(case: str, checkout: Path, folder: Path, label: str) -> dict:
    out = folder / f"{label}-{case}.png"
    out.unlink(missing_ok=True)
    # Run from the temporary folder: `python -m` and `-c` put the working directory first on
    # the path, where a checkout would shadow PYTHONPATH's.
    wall, cpu, peak, log = run_child(argv_of(case, out), env_of(checkout, folder / f"pycache-{label}"),
                                     cwd=folder)
    stages = stage_times(log, WHOLE)
    outside = wall - sum(stages[f"{s} s"] for s in WHOLE) if case != "import" else wall
    return {"wall s": wall, "cpu s": cpu, "peak GB": peak, **stage_times(log), "outside s": outside,
            "png": digest(out)}


def summary(runs: list[dict]) -> dict:
    row = {"runs": len(runs), "peak GB": max(r["peak GB"] for r in runs)}
    for key in ("wall s", "cpu s", "outside s", *(f"{s} s" for s in STAGES)):
        values = [r[key] for r in runs]
        row[key] = statistics.median(values)
        row[f"{key} range"] = (min(values), max(values))
    return row


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--baseline", help="a checkout of forestcl to measure side by side")
    p.add_argument("--rounds", type=int, default=5, help="alternating runs of each checkout (5)")
    p.add_argument("--cases", default="import,default", help=f"of {', '.join(CASES)} (import,default)")
    args = p.parse_args(argv)
    cases = args.cases.split(",")
    unknown = sorted(set(cases) - set(CASES))
    if unknown:
        p.error(f"--cases: unknown {', '.join(unknown)}; choose from {', '.join(CASES)}")
    checkouts = {"this": HERE}
    if args.baseline:
        checkouts["baseline"] = Path(args.baseline).resolve()
        if not (checkouts["baseline"] / "forestcl" / "__init__.py").is_file():
            p.error(f"--baseline: {args.baseline} holds no forestcl package")
    reference = digest(HERE / "docs" / "forest.png")

    lines = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for case in cases:
            for label, checkout in checkouts.items():     # warm-up, not counted
                run(case, checkout, folder, label)
            runs = {label: [] for label in checkouts}
            for k in range(args.rounds):
                for label, checkout in checkouts.items():
                    runs[label].append(run(case, checkout, folder, label))
                    r = runs[label][-1]
                    print(f"{case} round {k + 1} {label}: {r['wall s']:.2f} s wall, {r['cpu s']:.2f} s CPU, "
                          f"{r['peak GB']:.2f} GB", file=sys.stderr)
            rows = {label: summary(r) for label, r in runs.items()}
            lines += [f"### {case}", "",
                      "| checkout | wall (range) | CPU (range) | peak | outside the stages | "
                      + " | ".join(STAGES) + " |", "|---" * (5 + len(STAGES)) + "|"]
            for label, row in rows.items():
                lines.append(f"| {label} ({checkouts[label]}) | {row['wall s']:.2f} s "
                             f"({row['wall s range'][0]:.2f}–{row['wall s range'][1]:.2f}) | "
                             f"{row['cpu s']:.2f} s ({row['cpu s range'][0]:.2f}–{row['cpu s range'][1]:.2f}) | "
                             f"{row['peak GB']:.2f} GB | {row['outside s']:.2f} s | "
                             + " | ".join(f"{row[f'{s} s']:.2f}" for s in STAGES) + " |")
            if "baseline" in rows:
                a, b = rows["this"], rows["baseline"]
                lines.append(f"\nthis / baseline: wall {a['wall s'] / b['wall s']:.2f}, CPU "
                             f"{a['cpu s'] / b['cpu s']:.2f}, peak {a['peak GB'] / b['peak GB']:.2f}, "
                             f"outside the stages {a['outside s'] / b['outside s']:.2f}")
            pngs = {r["png"] for rs in runs.values() for r in rs}
            if pngs != {None}:
                same = "the same bytes" if len(pngs) == 1 else f"{len(pngs)} different pictures"
                docs = f"; docs/forest.png's: {pngs == {reference}}" if case == "default" else ""
                lines.append(f"\npictures of every run: {same}{docs}")
            lines.append("")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
