"""Benchmark: the whole AMB spindle spec (``maglev design specs/spindle.yaml``), wall and CPU time.

Runs the pipeline in this process (``run_spec``, every design and check the
spec has) and prints, per design, gamma_opt, the certified gamma, the LMI solve
times and the stage times, then the whole run's wall time and this process's
CPU time (``time.process_time``: on a shared machine the wall time is inflated
by the other processes, the CPU time much less). The issue-17 target is a
whole run under 2 minutes.

    .venv/bin/python bench/spindle.py
    .venv/bin/python bench/spindle.py --only r003 --only nominal
    .venv/bin/python bench/spindle.py --beside-zeta 1e-3   # and the robust designs at zeta = 1e-3 beside
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "specs" / "spindle.yaml"


def run(only: list[str] | None = None, verbose: bool = False, zeta: float | None = None) -> dict:
    """Run the spindle spec once; return wall and CPU seconds and per-design numbers.

    Parameters
    ----------
    only : list of str, optional
        Design names to run (default: all).
    verbose : bool
        Print the pipeline's progress lines.
    zeta : float, optional
        Solve the robust designs at this filter damping instead (the nominal design and the
        disturbance study dropped, no check_zeta): the comparison run of ``--beside-zeta``.

    Returns
    -------
    dict
        ``wall_s``, ``cpu_s``, ``load_average`` and ``designs`` (name -> gamma, gamma_opt, solve times).
    """
    from maglev_cli.pipeline.run import run_spec
    from maglev_cli.spec import parse_spec
    import yaml

    text = SPEC.read_text()
    if only or zeta is not None:
        data = yaml.safe_load(text)
        data["designs"] = {k: v for k, v in data["designs"].items() if not only or k in only}
        if zeta is not None:
            data["systems"]["unbalance"]["disturbance_filter"]["zeta"] = zeta
            data["designs"] = {k: {kk: vv for kk, vv in v.items() if kk != "check_zeta"}
                               for k, v in data["designs"].items() if v.get("method") == "robust_lmi"}
            data.pop("disturbance_study", None)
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
            "zeta": a.get("zeta"),
            "rp_mu": (a.get("rp_mu_upper"), a.get("rp_mu_lower")),
            "check_zeta": a.get("check_zeta"),
            "check_zeta_gamma_grid": a.get("check_zeta_worst_grid_norm"),
            "check_zeta_rp_mu": (a.get("check_zeta_rp_mu_upper"), a.get("check_zeta_rp_mu_lower")),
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
    ap.add_argument("--beside-zeta", type=float, default=None,
                    help="also solve the robust designs at this damping (1e-3: the designs before issue 17) and "
                         "print their gamma beside the spec's")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    r = run(args.only, args.verbose)
    print(f"  specs/spindle.yaml: wall {r['wall_s']:.1f} s, CPU (this process) {r['cpu_s']:.1f} s, "
          f"load average at start {r['load_average']:.2f}; target: under 120 s")
    print("  design    zeta     gamma_opt   gamma      RP mu upper/lower   LMI synthesis s   "
          "check_zeta: zeta, worst grid norm, RP mu upper/lower, passed")
    for name, d in r["designs"].items():
        mu = "-" if d["rp_mu"][0] is None else f"{d['rp_mu'][0]:.4f}/{d['rp_mu'][1]:.4f}"
        chk = "-" if d["check_zeta"] is None else (
            f"{d['check_zeta']:g}, {d['check_zeta_gamma_grid']:.5g}, {d['check_zeta_rp_mu'][0]:.4f}/"
            f"{d['check_zeta_rp_mu'][1]:.4f}, {d['check_zeta_passed']}")
        zeta = "-" if d["zeta"] is None else f"{d['zeta']:g}"
        print(f"  {name:<9} {zeta:<8} {d['gamma_optimal']:<11.5g} {d['gamma']:<10.5g} {mu:<19} "
              f"{d['lmi_total_time_s']:<17.1f} {chk}")
    if args.beside_zeta is not None:
        b = run(args.only, args.verbose, zeta=args.beside_zeta)
        print(f"  the robust designs solved again at zeta = {args.beside_zeta:g} (wall {b['wall_s']:.1f} s, "
              f"CPU {b['cpu_s']:.1f} s; not part of the spec's run):")
        print(f"  design    gamma at zeta = {args.beside_zeta:g} (gamma_opt)   gamma at the spec's zeta (gamma_opt)")
        for name, d in b["designs"].items():
            m = r["designs"].get(name, {})
            print(f"  {name:<9} {d['gamma']:.5g} ({d['gamma_optimal']:.5g})"
                  f"{'':<16}{m.get('gamma', float('nan')):.5g} ({m.get('gamma_optimal', float('nan')):.5g})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
