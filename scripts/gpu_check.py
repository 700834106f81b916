#!/usr/bin/env python3
"""A GPU's figures in one run: install, check, test and measure forestcl on the first GPU that
OpenCL lists, and print what it found.

    python scripts/gpu_check.py [--out gpu-out] [--no-install] [--quick] [--device P:D]

Run from a checkout on a machine whose GPU driver brings its OpenCL implementation (NVIDIA's
and AMD's do: /etc/OpenCL/vendors). Steps, each timed, each allowed to fail without stopping
the rest:

1. install: `pip install -e ".[bench]"` into this interpreter (skipped with --no-install);
2. devices: `forestcl devices`, and the GPU chosen (the first device of type GPU);
3. selftest: `forestcl selftest --device P:D`;
4. tests: the device tests, the wind's and the refit's on every OpenCL device the machine has
   (tests/test_devices.py, test_skin.py, test_refit.py: the GPU's driver is one of them);
5. benchmark: `scripts/benchmark.py --quick` (every device, work-group sizes, Embree and
   Mitsuba beside it), the wind frames (`scripts/bench_wind_frames.py`) with the GPU as the
   default device (PYOPENCL_CTX);
6. forest: scripts/bench_scale.py's million-tree case (`1m`; `100k` with --quick) through the
   command line on the GPU: wall time, peak memory and the stages.

Writes every step's output to --out and prints a summary of the figures. Nothing in CI or the
tests runs it.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def step(name: str, command: list[str], out: Path, env=None, timeout: float = 900) -> tuple[int, float, str]:
    """Run `command` in the checkout; its output goes to out/<name>.log. Returns its exit
    status (124 past `timeout`), seconds and output."""
    start = time.perf_counter()
    try:
        r = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)
        code, text = r.returncode, r.stdout + r.stderr
    except subprocess.TimeoutExpired as e:
        code, text = 124, f"{(e.stdout or b'').decode(errors='replace')}\n... timed out after {timeout:g} s"
    seconds = time.perf_counter() - start
    (out / f"{name}.log").write_text(f"$ {' '.join(command)}\n{text}")
    print(f"== {name}: exit {code}, {seconds:.1f} s", flush=True)
    return code, seconds, text


def first_gpu() -> str | None:
    """P:D of the first OpenCL device of type GPU, or None (Oclgrind, a simulator that calls
    its device a GPU, aside)."""
    import pyopencl as cl
    for i, platform in enumerate(cl.get_platforms()):
        for j, device in enumerate(platform.get_devices()):
            if device.type & cl.device_type.GPU and "Oclgrind" not in platform.name:
                print(f"   GPU {i}:{j}: {device.name.strip()} ({platform.name.strip()}), "
                      f"{device.max_compute_units} compute units, "
                      f"{device.global_mem_size / 2**30:.1f} GiB")
                return f"{i}:{j}"
    return None


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("gpu-out"))
    p.add_argument("--no-install", action="store_true", help="use forestcl as it is installed")
    p.add_argument("--device", metavar="P:D", help="this device instead of the first GPU")
    p.add_argument("--quick", action="store_true", help="the selftest, the wind frames and a 100,000-tree forest only")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    py = sys.executable
    if not args.no_install:
        step("install", [py, "-m", "pip", "install", "-q", "-e", ".[bench]"], args.out, timeout=1200)
    step("devices", [py, "-m", "forestcl", "devices"], args.out)
    gpu = args.device or first_gpu()
    if gpu is None:
        print("no OpenCL GPU: nothing more to check (is the driver's ICD in /etc/OpenCL/vendors?)")
        return 1
    on_gpu = {**os.environ, "PYOPENCL_CTX": gpu}
    figures = {}
    code, seconds, _ = step("selftest", [py, "-m", "forestcl", "selftest", "--device", gpu], args.out)
    figures["selftest"] = f"{'passed' if code == 0 else 'FAILED'} in {seconds:.1f} s"
    if not args.quick:
        code, seconds, text = step("tests", [py, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                                             "tests/test_devices.py", "tests/test_skin.py",
                                             "tests/test_refit.py"], args.out, env=on_gpu, timeout=1800)
        figures["tests"] = (text.strip().splitlines() or ["no output"])[-1]
        step("benchmark", [py, "scripts/benchmark.py", "--quick", "--out", str(args.out / "benchmark")],
             args.out, timeout=1800)
        table = args.out / "benchmark" / "benchmark.md"
        figures["benchmark"] = str(table) if table.exists() else "no table"
    _, _, text = step("wind frames", [py, "scripts/bench_wind_frames.py", "--rounds", "5",
                                      "--skip", "rays"], args.out, env=on_gpu)
    figures["wind frames"] = " | ".join(line.strip() for line in text.splitlines()
                                        if re.search(r" x (turntable|still)|target", line))
    case = "100k" if args.quick else "1m"
    code, seconds, text = step("forest", [py, "scripts/bench_scale.py", "--cases", case, "--repeat", "1",
                                          "--no-baseline", "--out", str(args.out / "scale")],
                               args.out, env=on_gpu, timeout=1500)
    table = args.out / "scale" / "scale.md"
    figures[f"bench_scale {case}"] = (table.read_text().strip() if code == 0 and table.exists()
                                      else f"FAILED (exit {code}): see {args.out}/forest.log")
    print("\nfigures (GPU " + gpu + "):")
    for name, value in figures.items():
        print(f"  {name}: {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
