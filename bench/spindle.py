"""Benchmark: the whole AMB spindle spec (``maglev design specs/spindle.yaml``), wall and CPU time.

Runs the pipeline in this process (``run_spec``, every design and check the
spec has) and prints, per design, gamma_opt, the certified gamma, the LMI solve
times and the stage times, then the whole run's wall time and this process's
CPU time (``time.process_time``: on a shared machine the wall time is inflated
by the other processes, the CPU time much less). The issue-17 target is a
whole run under 2 minutes.

    .venv/bin/python bench/spindle.py
    .venv/bin/python bench/spindle.py --only r003 --only nominal
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "specs" / "spindle.yaml"


def run(only: list[str] | None = None, verbose: bool = False) -> dict:
    """Run the spindle spec once; return wall and CPU seconds and per-design numbers.

    Parameters
    ----------
    only : list of str, optional
        Design names to run (default: all).
    verbose : bool
        Print the pipeline's progress lines.

    Returns
    -------
    dict
        ``wall_s``, ``cpu_s``, ``load_average`` and ``designs`` (name -> gamma, gamma_opt, solve times).
    """
    from maglev_cli.pipeline.run import run_spec
    from maglev_cli.spec import parse_spec
    import yaml

    text = SPEC.read_text()
    if only:
        data = yaml.safe_load(text)
        data["designs"] = {k: v for k, v in data["designs"].items() if k in only}
        text = yaml.safe_dump(data, sort_keys=False)
    spec = parse_spec(text)
    lines: list[str] = []

    def progress(line: str) -> None:
        lines.append(line)
        if verbose:
            print("  " + line, flush=True)

    load = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    result = run_spec(spec, text, progress)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    designs = {}
    for d in result.designs:
        a = d.attrs
        designs[d.name] = {
            "gamma": float(d.gamma) if d.gamma is not None else float("nan"),
            "gamma_optimal": float(a.get("gamma_optimal", float("nan"))),
            "lmi_total_time_s": float(a.get("lmi_total_time_s", float("nan"))),
            "check_zeta_passed": a.get("check_zeta_passed"),
            "failed": getattr(d, "error", None),
        }
    return {"wall_s": wall, "cpu_s": cpu, "load_average": load, "designs": designs, "progress": lines}


def main(argv=None) -> int:
    """Command line: run and print the table.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        0 when the run finished.
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", action="append", default=None, help="run only this design (repeatable)")
    ap.add_argument("-v", "--verbose", action="store_true", help="print the pipeline's progress")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    r = run(args.only, args.verbose)
    print(f"  specs/spindle.yaml: wall {r['wall_s']:.1f} s, CPU (this process) {r['cpu_s']:.1f} s, "
          f"load average at start {r['load_average']:.2f}; target: under 120 s")
    print("  design    gamma_opt   gamma      LMI synthesis s   check_zeta passed")
    for name, d in r["designs"].items():
        print(f"  {name:<9} {d['gamma_optimal']:<11.5g} {d['gamma']:<10.5g} {d['lmi_total_time_s']:<17.1f} "
              f"{d['check_zeta_passed']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
