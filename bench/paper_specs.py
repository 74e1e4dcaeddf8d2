"""Whole ``maglev design`` runs of the paper specs, wall and CPU time, optionally two source trees one after the other.

Run: ``.venv/bin/python bench/paper_specs.py [--specs beam ball stage] [--tree DIR ...] [--out DIR]``
(not part of ``make bench``: about 2 1/2 minutes per tree on a quiet machine).

Each run is the CLI (``maglev design specs/<name>.yaml --quiet``) in a child process with ``PYTHONPATH``
set to the tree, so an older checkout (``git worktree add /tmp/old <commit>``) is timed with the same
interpreter and packages; the specs are read from each tree. Printed per spec and tree: exit code,
wall seconds, CPU seconds of the child and its children (the stage's sweeps run in worker processes,
so its CPU exceeds its wall time), the load average after the run, and the verdict line. Issue 17's
"the beam, ball and stage keep their speed" is measured by giving the last stop's checkout and this one:
the runs alternate per spec, so both see the same load.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_CLI = "import sys; from maglev_cli.cli import app; sys.argv[0] = 'maglev'; sys.exit(app())"


def run_design(tree: Path, spec: str, out: Path) -> dict:
    """One ``maglev design`` of ``tree/specs/<spec>.yaml`` into ``out``: rc, wall, cpu, load, verdict."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", _CLI, "design", str(tree / "specs" / f"{spec}.yaml"), "--out", str(out),
                        "--quiet"], cwd=tree, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    lines = (p.stdout + p.stderr).strip().splitlines()
    return {"rc": p.returncode, "wall": wall, "cpu": cpu, "load": os.getloadavg()[0], "verdict": lines[-1] if lines else ""}


def main(argv=None) -> int:
    """Time the specs on each tree and print one line per run."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--specs", nargs="+", default=["beam", "ball", "stage"])
    ap.add_argument("--tree", nargs="+", type=Path, default=[ROOT], help="source trees (default: this one)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/maglev_paper_specs"))
    args = ap.parse_args(argv)
    print(f"{'spec':>6}  {'tree':<28} {'rc':>3} {'wall s':>8} {'cpu s':>8} {'load':>5}  verdict")
    for spec in args.specs:
        for i, tree in enumerate(args.tree):
            r = run_design(tree.resolve(), spec, args.out / f"tree{i}")
            print(f"{spec:>6}  {str(tree):<28} {r['rc']:>3} {r['wall']:>8.1f} {r['cpu']:>8.1f} {r['load']:>5.2f}  {r['verdict']}",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
