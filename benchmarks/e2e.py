"""End-to-end timing: ``skillweave demo`` wall time per phase, ending with ONE JSON line.

Usage: ``python benchmarks/e2e.py [--full] [--seed S]`` (default: ``--quick``). The figures
depend on the machine's load (the demo runs six processes); say under what load they were taken.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--full", action="store_true", help="the full demo instead of --quick")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    workdir = Path(tempfile.mkdtemp(prefix="skillweave-bench-"))
    argv = [sys.executable, "-m", "shared.cli", "demo", "--seed", str(args.seed), "--workdir", str(workdir)]
    if not args.full:
        argv.append("--quick")
    t0 = time.monotonic()
    proc = subprocess.run(argv, capture_output=True, text=True, env=dict(os.environ))
    wall = time.monotonic() - t0
    summary = json.loads((workdir / "demo.json").read_text()) if (workdir / "demo.json").exists() else {}
    rows = summary.get("rows", [])
    judged = [r for r in rows if r.get("success") is not None]
    for k, v in summary.get("timings", {}).items():
        print(f"{k:32s} {v:8.1f} s")
    print(f"{'process wall time':32s} {wall:8.1f} s")
    print(f"judged turns successful: {sum(bool(r['success']) for r in judged)}/{len(judged)}")
    print(
        json.dumps(
            {
                "benchmark": "e2e_demo",
                "variant": "full" if args.full else "quick",
                "ok": proc.returncode == 0 and bool(summary.get("ok")),
                "wall_s": round(wall, 1),
                "timings": summary.get("timings", {}),
                "judged_success": sum(bool(r["success"]) for r in judged),
                "judged_turns": len(judged),
                "load_avg_1m": os.getloadavg()[0],
            }
        )
    )
    return 0 if proc.returncode == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
