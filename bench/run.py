"""Benchmark: maglev against dkpy on the flexible-beam mu-synthesis problem.

Run with ``make bench`` (or ``.venv/bin/python bench/run.py --help``). In one
run it measures

1. ``maglev design specs/beam.yaml`` stage by stage (library call) and the
   whole CLI once (subprocess);
2. dkpy's D-K iteration on the same generalized plant (child process with a
   timeout, see :mod:`dkpy_problem`);
3. maglev's own D-K stage on the same plant;
4. both final controllers (and the paper's K2) re-checked on one dense common
   grid with the same mu routine (:mod:`common_grid`);
5. mu bounds alone: maglev's ``mu_bounds`` against dkpy's ``SsvLmiBisection``
   on the same 1000 closed-loop matrices;
6. mixed mu on the levitated-ball loop;
7. complex mu bounds for 4, 16 and 64 scalar blocks on 300 frequencies (:mod:`mu_blocks`);
8. optimal-gamma H-infinity synthesis against a plain SB10AD bisection on the
   beam and random plants of order 10, 40, 160 (:mod:`hinf_scaling`);
9. one D-K iteration against plant order 10, 40, 160 (:mod:`dk_scaling`);
10. the whole spindle spec, wall and CPU time (:mod:`spindle`; ``--skip-spindle`` leaves it out).

Every stage is independent: one that fails prints its error and the others
still run; the final table says FAILED where a number is missing. What the
numbers mean: bench/README.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict
import traceback
from importlib import metadata
from pathlib import Path

import maglev_cli  # noqa: F401  (first: it pins BLAS to one thread before numpy loads)
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SPEC = "specs/beam.yaml"
OMEGA_MIN, OMEGA_MAX = 1e-3, 1e5  # the spec's analysis range (rad/s)
sys.path.insert(0, str(Path(__file__).resolve().parent))

from common_grid import MP_DIGITS, common_grid_recheck  # noqa: E402
from dkpy_problem import run_dkpy_dk, run_dkpy_ssv  # noqa: E402


# ----------------------------------------------------------------------------- helpers


def header(title: str) -> None:
    print(f"\n=== {title} " + "=" * max(3, 74 - len(title)), flush=True)


def error_text(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


def report_failure(results: dict, key: str, exc: BaseException) -> None:
    """Print the error (with the last traceback frames) and record it."""
    results[key] = {"error": error_text(exc)}
    tb = traceback.format_exception(type(exc), exc, exc.__traceback__)
    print("  FAILED: " + error_text(exc))
    print("  " + "".join(tb[-3:]).replace("\n", "\n  ").rstrip())


def version(pkg: str) -> str:
    try:
        return metadata.version(pkg)
    except metadata.PackageNotFoundError:
        return "not installed"


def load_problem():
    """The spec and its generalized plant, exactly as the pipeline builds them."""
    from maglev_cli.model.build import build_generalized_plant, build_plant
    from maglev_cli.spec import load_spec

    spec, _ = load_spec(SPEC)
    gp = build_generalized_plant(spec, build_plant(spec))
    return spec, gp


def fmt(x, spec: str = ".4f") -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "NO"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, str):
        return x
    return format(float(x), spec)


# ----------------------------------------------------------------------------- stages


def stage_pipeline(results: dict) -> None:
    """1a. The whole pipeline through the library, stage by stage."""
    from maglev_cli.pipeline.run import run_design_file

    lines: list[str] = []

    def progress(line: str) -> None:
        lines.append(line)
        print("  | " + line.replace("\n", "\n  | "), flush=True)

    with tempfile.TemporaryDirectory() as tmp:
        out = run_design_file(SPEC, tmp, progress=progress)
    # write/report times are only on the progress channel; read them back from there.
    timed = {m[1]: float(m[2]) for m in (re.match(r"^\[(.+)\] done in ([0-9.]+) s", s) for s in lines) if m}
    stage_times = {k: float(v) for k, v in out.run.stage_times.items()}
    print("  run.stage_times:")
    for k, v in stage_times.items():
        print(f"    {k:<40s} {v:8.3f} s")
    for d in out.run.designs:
        for k, v in dict(d.stage_times).items():
            print(f"    design {d.name}: {k:<32s} {float(v):8.3f} s")
    print("  timed stages from the progress lines:")
    for k, v in timed.items():
        print(f"    {k:<40s} {v:8.3f} s")
    print(f"  wall_time_s (run_design_file)            {out.wall_time_s:8.3f} s")
    results["pipeline"] = {"stage_times": stage_times, "progress_times": timed, "wall_time_s": out.wall_time_s}


def stage_cli(results: dict, timeout_s: float) -> None:
    """1b. ``maglev design`` once as a user runs it (includes interpreter start and imports)."""
    exe = Path(sys.executable).parent / "maglev"
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run(
            [str(exe), "design", SPEC, "--out", tmp], capture_output=True, text=True, timeout=timeout_s, cwd=ROOT
        )
        wall = time.perf_counter() - t0
    tail = (proc.stdout.strip().splitlines() or [""])[-8:]
    print("  last lines of its output:")
    for s in tail:
        print("  | " + s)
    if proc.stderr.strip():
        print("  stderr: " + proc.stderr.strip().splitlines()[-1])
    print(f"  exit code {proc.returncode}, wall time {wall:.2f} s")
    results["cli"] = {"wall_time_s": wall, "exit_code": proc.returncode}
    if proc.returncode != 0:
        results["cli"]["error"] = (proc.stderr.strip().splitlines() or ["(no stderr)"])[-1]


def stage_maglev_dk(results: dict, spec, gp, iterations: int):
    """3. maglev's D-K stage alone (K steps, mu analysis per iteration, D fits)."""
    from maglev_cli.verification.robustness import verify_controller
    from maglev_cli.synthesis.musyn.dk import dk_iteration

    design = spec.designs["dk"].model_copy(update={"max_iterations": iterations})

    def verify(K):
        return verify_controller(gp, K, "full", omega_min=OMEGA_MIN, omega_max=OMEGA_MAX, points_per_decade=60)

    print(f"  design 'dk': first_gamma={design.first_gamma}, d_order={design.d_order}, max_iterations={iterations}")
    t0 = time.perf_counter()
    its, best, msgs = dk_iteration(
        gp, design, verify, progress=lambda s: print("  | " + s.replace("\n", "\n  | "), flush=True)
    )
    dt = time.perf_counter() - t0
    for m in msgs:
        print("  message: " + m)
    K = its[best].controller
    print(f"  D-K stage {dt:.2f} s, {len(its)} K steps, best iteration {best + 1}: "
          f"mu {its[best].mu_peak:.4f} on its own grid, K order {K.nstates}")
    results["maglev_dk"] = {
        "time_s": dt, "k_steps": len(its), "best": best + 1, "mu_peak_own_grid": its[best].mu_peak,
        "K_order": int(K.nstates), "messages": msgs,
        "per_iteration": [{"k": it.k, "gamma": it.gamma, "mu": it.mu_peak, "time_s": it.time_s} for it in its],
    }
    return K


def stage_dkpy_dk(results: dict, gp, n_iterations: int, ppd: int, n_jobs: int, timeout_s: float):
    """2. dkpy's D-K iteration on the same plant, in a child process."""
    import control as ct

    n_freq = int(round(np.log10(OMEGA_MAX / OMEGA_MIN) * ppd)) + 1
    omega = np.logspace(np.log10(OMEGA_MIN), np.log10(OMEGA_MAX), n_freq)
    print(f"  DkIterFixedOrder(HinfSynSlicot, SsvLmiBisection(n_jobs={n_jobs}), DScaleFitSlicot, "
          f"n_iterations={n_iterations}, fit_order=1), {n_freq} log-spaced frequencies, timeout {timeout_s:.0f} s")
    r = run_dkpy_dk(gp.system, gp.n_y, gp.n_u, omega, n_iterations=n_iterations, fit_order=1,
                    n_jobs=n_jobs, timeout_s=timeout_s)
    for i, k in enumerate(r.get("k_steps", [])):
        print(f"  | K step {i + 1}: hinfsyn gamma {fmt(k['gamma'])} on a {k['plant_order']}-state plant, "
              f"K order {k['K_order']}, {k['time_s']:.2f} s")
    for i, s in enumerate(r.get("ssv_steps", [])):
        print(f"  | mu step {i + 1}: SsvLmiBisection on {s['n_freq']} frequencies, peak {fmt(s['mu_peak'])}, "
              f"{s['time_s']:.2f} s")
    entry = {
        "n_freq": n_freq, "n_iterations": n_iterations, "n_jobs": n_jobs,
        "child_wall_s": r.get("child_wall_s"),
        "k_step_details": [{k: v for k, v in s.items() if k != "K"} for s in r.get("k_steps", [])],
        "ssv_steps": r.get("ssv_steps", []),
    }
    results["dkpy_dk"] = entry
    if r.get("error"):
        entry["error"] = r["error"]
        print("  FAILED: " + r["error"].strip().replace("\n", "\n  "))
        return None
    K = ct.ss(*r["K"])
    entry.update(time_s=r["time_s"], mu_peak_own_grid=r["mu_peak_own_grid"], K_order=int(K.nstates),
                 k_steps=len(r["k_steps"]))
    t_k = sum(s["time_s"] for s in r["k_steps"])
    t_mu = sum(s["time_s"] for s in r["ssv_steps"])
    print(f"  D-K stage {r['time_s']:.2f} s (K steps {t_k:.2f} s, mu {t_mu:.2f} s, D fits and rest "
          f"{r['time_s'] - t_k - t_mu:.2f} s); returned controller: last iteration, mu "
          f"{r['mu_peak_own_grid']:.4f} on its grid, order {K.nstates}")
    return K


def stage_recheck(results: dict, gp, controllers: dict, n_points: int) -> None:
    """4. Every available controller on the same dense grid with the same mu routine."""
    out = {}
    for name, K in controllers.items():
        if K is None:
            print(f"  {name:<18s} no controller (its stage failed)")
            continue
        try:
            r = common_grid_recheck(gp, K, n=n_points, omega_min=OMEGA_MIN, omega_max=OMEGA_MAX)
        except Exception as exc:  # noqa: BLE001 - print and go on with the others
            report_failure(out, name, exc)
            continue
        out[name] = asdict(r)
        mp_text = "n/a (no mpmath)" if r.max_real_pole_mp is None else f"{r.max_real_pole_mp:.3g}"
        print(f"  {name:<11s} stable: {fmt(r.stable)} [{r.verdict_from}]; max Re pole float64 {r.max_real_pole_f64:.3g}, "
              f"{MP_DIGITS}-digit {mp_text}; Nyquist RHP poles {fmt(r.nyquist_rhp_poles)}")
        print(f"  {'':<11s} mu upper {r.mu_upper_peak:.5f}  lower {r.mu_lower_peak:.5f}  at {r.omega_peak:.4g} rad/s "
              f"[{r.n_points} points, {r.time_s:.2f} s]; response check: state space vs frequency-wise LFT "
              f"differ by {r.response_rel_diff:.1e}, mu peak {r.mu_peak_lft:.5f}")
        if r.stable is not None and (r.max_real_pole_f64 < -1e-9) != r.stable:
            print(f"  {'':<11s} NOTE: float64 eigenvalues of this closed loop give the wrong answer "
                  "(ill-conditioned controller realization); verify_controller would misjudge it")
    results["recheck"] = out


def stage_mu_timing(results: dict, spec, gp, n_freq: int, n_jobs: int, timeout_s: float, repeats: int = 3) -> None:
    """5. mu bounds alone on the same matrices: the beam closed loop with the paper's K1."""
    from maglev_cli.model.lti import lti_system
    from maglev_cli.mu.bounds import mu_bounds
    from maglev_cli.systems import frequency_response, lower_lft

    K1 = lti_system(spec.references["K1"], "references.K1")
    cl = lower_lft(gp.system, K1, gp.n_y, gp.n_u)
    omega = np.logspace(np.log10(OMEGA_MIN), np.log10(OMEGA_MAX), n_freq)
    M = frequency_response(cl, omega)[: gp.structure.n_z, : gp.structure.n_w]
    print(f"  closed loop with the paper's K1 (eq. 19), M is {M.shape[0]}x{M.shape[1]} at {n_freq} frequencies")
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        mb = mu_bounds(M, gp.structure, omega=omega)
        times.append(time.perf_counter() - t0)
    t_maglev = min(times)
    print(f"  maglev mu_bounds (upper + certified lower): best of {repeats} {t_maglev:.4f} s "
          f"({1e3 * t_maglev / n_freq:.3f} ms/frequency), peak upper {mb.peak_upper:.5f}, lower {mb.peak_lower:.5f}")
    entry = {"n_freq": n_freq, "maglev_time_s": t_maglev, "maglev_peak_upper": mb.peak_upper,
             "maglev_peak_lower": mb.peak_lower, "dkpy_n_jobs": n_jobs}
    results["mu_timing"] = entry
    r = run_dkpy_ssv(M, n_jobs=n_jobs, timeout_s=timeout_s)
    if r.get("error") and r.get("mu") is None:
        entry["error"] = r["error"]
        print("  dkpy SsvLmiBisection FAILED: " + r["error"].strip().replace("\n", "\n  "))
        return
    mu = r["mu"]
    rel = np.abs(mu - mb.upper) / mb.upper
    big = mb.upper >= 0.1 * mb.peak_upper  # where dkpy's absolute bisection tolerance (1e-5) is not what counts
    below_lower = int(np.sum(mu < mb.lower * (1 - 1e-6)))
    below_upper = int(np.sum(mu < mb.upper * (1 - 1e-9)))
    entry.update(dkpy_time_s=r["time_s"], dkpy_peak_upper=float(np.nanmax(mu)),
                 max_rel_diff_upper=float(np.nanmax(rel)), max_rel_diff_upper_above_10pct=float(np.nanmax(rel[big])),
                 dkpy_below_certified_lower=below_lower, dkpy_below_maglev_upper=below_upper)
    if r.get("error"):
        entry["dkpy_warning"] = r["error"]
        print("  dkpy: " + r["error"])
    print(f"  dkpy SsvLmiBisection (upper only, n_jobs={n_jobs}): {r['time_s']:.2f} s "
          f"({1e3 * r['time_s'] / n_freq:.1f} ms/frequency), peak upper {np.nanmax(mu):.5f}")
    print(f"  upper bounds: max relative difference {np.nanmax(rel):.2e} over all frequencies, "
          f"{np.nanmax(rel[big]):.2e} where mu >= 10% of its peak")
    print(f"  dkpy's upper bound is below maglev's upper bound at {below_upper} and below maglev's certified "
          f"lower bound at {below_lower} of {n_freq} frequencies")


def stage_ball_mu(results: dict, n_freq: int, dkpy_freqs: int, n_jobs: int, timeout_s: float, repeats: int = 3) -> None:
    """6. Mixed mu on the levitated-ball loop (specs/ball.yaml with the published controller), 5x5, 3 real blocks."""
    from maglev_cli.mu.bounds import mu_bounds
    from maglev_cli.model.build import build_generalized_plant, build_plant
    from maglev_cli.model.plants import ball
    from maglev_cli.spec import load_spec
    from maglev_cli.systems import frequency_response, lower_lft

    spec, _ = load_spec("specs/ball.yaml")
    gp = build_generalized_plant(spec, build_plant(spec))
    cl = lower_lft(gp.system, ball.published_controller(), gp.n_y, gp.n_u)
    omega = np.logspace(-3, 5, n_freq)
    M = frequency_response(cl, omega)[: gp.structure.n_z, : gp.structure.n_w]
    from mu_mixed import svd_reference  # bench/mu_mixed.py: the SVD unit of issue 17's target

    times, ctimes, cpus = [], [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        mb = mu_bounds(M, gp.structure, omega=omega)
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        t0 = time.perf_counter()
        mc = mu_bounds(M, gp.structure.complexified(), omega=omega)
        ctimes.append(time.perf_counter() - t0)
    s_only, s_uv = svd_reference(M)
    i = mb.peak_index
    print(f"  ball loop {M.shape[0]}x{M.shape[1]}, blocks {[b.kind for b in gp.structure.blocks]}, {n_freq} frequencies")
    print(f"  maglev mixed mu (upper + certified lower): best of {repeats} {min(times):.3f} s; peak upper "
          f"{mb.peak_upper:.5f}, lower {mb.peak_lower:.5f}, gap at the peak {100 * mb.gap[i]:.2f} %")
    print(f"  mixed mu CPU time {min(cpus):.3f} s = {min(cpus) / s_only:.0f}x one batched SVD of the stack "
          f"({1e3 * s_only:.2f} ms CPU, singular values only; {min(cpus) / s_uv:.0f}x the SVD with U, V, "
          f"{1e3 * s_uv:.2f} ms); target 50x")
    print(f"  maglev complex mu (all blocks complex):    best of {repeats} {min(ctimes):.3f} s; peak upper {mc.peak_upper:.5f}")
    entry = {"n_freq": n_freq, "maglev_mixed_time_s": min(times), "maglev_complex_time_s": min(ctimes),
             "maglev_mixed_cpu_s": min(cpus), "svd_cpu_s": s_only, "svd_uv_cpu_s": s_uv,
             "mixed_cpu_over_svd": min(cpus) / s_only,
             "mixed_peak_upper": mb.peak_upper, "mixed_peak_lower": mb.peak_lower, "complex_peak_upper": mc.peak_upper}
    results["ball_mu"] = entry
    sub = np.unique(np.linspace(0, n_freq - 1, dkpy_freqs).astype(int))
    r = run_dkpy_ssv(M[:, :, sub], n_jobs=n_jobs, timeout_s=timeout_s)
    if r.get("mu") is None:
        last = str(r.get("error", "")).strip().splitlines()[-1:] or ["no result"]
        entry["dkpy_error"] = last[0]
        print(f"  dkpy SsvLmiBisection (complex upper, every block complex) on {sub.size} frequencies FAILED: {last[0]}")
        return
    per = r["time_s"] / sub.size
    rel = np.abs(r["mu"] - mc.upper[sub]) / mc.upper[sub]
    entry.update(dkpy_freqs=int(sub.size), dkpy_time_s=r["time_s"], dkpy_per_frequency_s=per)
    print(f"  dkpy SsvLmiBisection (complex upper only) on {sub.size} of these frequencies: {r['time_s']:.2f} s "
          f"({1e3 * per:.1f} ms/frequency, {per * n_freq:.0f} s for all {n_freq}); max relative difference to maglev's "
          f"complex upper bound {np.nanmax(rel):.1e}")


# ----------------------------------------------------------------------------- summary


def summary(results: dict) -> None:
    header("summary")
    m, d = results.get("maglev_dk", {}), results.get("dkpy_dk", {})
    rc = results.get("recheck", {})
    rm, rd = rc.get("maglev", {}), rc.get("dkpy", {})
    m_failed, d_failed = "error" in m or not m, "error" in d or not d

    def cells(key: str, spec: str = ".4f", recheck: bool = False) -> tuple[str, str]:
        """The maglev and dkpy cells of one row; FAILED where that side's stage failed."""
        out = []
        for entry, failed in ((rm, m_failed), (rd, d_failed)) if recheck else ((m, m_failed), (d, d_failed)):
            v = entry.get(key)
            out.append("FAILED" if v is None and (failed or "error" in entry) else fmt(v, spec))
        return out[0], out[1]
    rows = [
        ("D-K stage time [s]", *cells("time_s", ".2f")),
        ("K steps done", *cells("k_steps", "d")),
        ("controller order", *cells("K_order", "d")),
        ("mu peak, own grid", *cells("mu_peak_own_grid")),
        ("closed loop stable (verdict)", *cells("stable", recheck=True)),
        ("  float64 eig max Re pole", *cells("max_real_pole_f64", ".3g", True)),
        (f"  {MP_DIGITS}-digit eig max Re pole", *cells("max_real_pole_mp", ".3g", True)),
        ("  Nyquist RHP closed-loop poles", *cells("nyquist_rhp_poles", "d", True)),
        ("common grid: mu upper peak", *cells("mu_upper_peak", ".5f", True)),
        ("common grid: mu lower peak", *cells("mu_lower_peak", ".5f", True)),
        ("common grid: peak at [rad/s]", *cells("omega_peak", ".4g", True)),
    ]
    mt = results.get("mu_timing", {})
    n = mt.get("n_freq", "?")
    rows += [
        (f"mu bounds, {n} freqs [s]", fmt(mt.get("maglev_time_s")) + " (up+low)",
         fmt(mt.get("dkpy_time_s"), ".2f") + " (upper)" if "dkpy_time_s" in mt else "FAILED"),
        (f"mu bounds, {n} freqs: peak upper", fmt(mt.get("maglev_peak_upper"), ".5f"),
         fmt(mt.get("dkpy_peak_upper"), ".5f")),
    ]
    w0 = max(len(r[0]) for r in rows)
    w1 = max(max(len(r[1]) for r in rows), len("maglev"))
    print(f"  {'':<{w0}s}  {'maglev':>{w1}s}  {'dkpy ' + version('dkpy'):>18s}")
    for a, b, c in rows:
        print(f"  {a:<{w0}s}  {b:>{w1}s}  {c:>18s}")
    if "time_s" in m and "time_s" in d:
        print(f"  D-K speed ratio (dkpy / maglev): {d['time_s'] / m['time_s']:.1f}x")
    else:
        print("  D-K speed ratio: not available (a D-K stage failed, see above)")
    if "dkpy_time_s" in mt:
        print(f"  mu-bounds speed ratio (dkpy upper only / maglev upper + lower): "
              f"{mt['dkpy_time_s'] / mt['maglev_time_s']:.0f}x; upper bounds agree to "
              f"{mt['max_rel_diff_upper_above_10pct']:.1e} where mu >= 10% of its peak "
              f"({mt['max_rel_diff_upper']:.1e} everywhere)")
    if "K2 (paper)" in rc and "mu_upper_peak" in rc["K2 (paper)"]:
        k2 = rc["K2 (paper)"]
        print(f"  reference: the paper's K2 (eq. 21) on the same grid: mu upper {k2['mu_upper_peak']:.4f}, "
              f"lower {k2['mu_lower_peak']:.4f}, stable {fmt(k2['stable'])}")
    p, c = results.get("pipeline", {}), results.get("cli", {})
    print(f"  maglev design {SPEC}: library {fmt(p.get('wall_time_s'), '.2f')} s, "
          f"CLI {fmt(c.get('wall_time_s'), '.2f')} s (exit code {c.get('exit_code', '?')})")
    failed = [k for k, v in results.items() if isinstance(v, dict) and "error" in v]
    failed += [f"recheck/{k}" for k, v in rc.items() if isinstance(v, dict) and "error" in v]
    if failed:
        print("  stages that failed: " + ", ".join(failed) + " (errors printed above)")


# ----------------------------------------------------------------------------- main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--dkpy-iterations", type=int, default=2, help="dkpy D fits (K steps = this + 1); default 2")
    ap.add_argument("--maglev-iterations", type=int, default=None,
                    help="maglev max_iterations (K steps); default dkpy-iterations + 1")
    ap.add_argument("--dkpy-ppd", type=int, default=20,
                    help="dkpy grid points per decade, default 20 (161 points); 60 = maglev's base density, 3x slower")
    ap.add_argument("--dkpy-jobs", type=int, default=1,
                    help="joblib n_jobs for dkpy's mu; default 1 (one core, like maglev); -1 = all cores, dkpy's default")
    ap.add_argument("--dkpy-timeout", type=float, default=300.0, help="seconds before dkpy's D-K is killed")
    ap.add_argument("--mu-freqs", type=int, default=1000, help="frequencies for the mu-bounds timing")
    ap.add_argument("--mu-timeout", type=float, default=240.0, help="seconds before dkpy's mu timing is killed")
    ap.add_argument("--grid-points", type=int, default=4000, help="log-spaced points of the common re-check grid")
    ap.add_argument("--cli-timeout", type=float, default=600.0, help="seconds before the CLI run is killed")
    ap.add_argument("--skip-pipeline", action="store_true", help="skip stage 1 (library and CLI design runs)")
    ap.add_argument("--skip-spindle", action="store_true", help="skip stage 10 (the whole spindle spec, minutes)")
    ap.add_argument("--skip-scaling", action="store_true", help="skip stages 8 and 9 (cost against plant order)")
    ap.add_argument("--scaling-orders", type=int, nargs="+", default=[10, 40, 160],
                    help="plant orders of stages 8 and 9, default 10 40 160")
    ap.add_argument("--quick", action="store_true", help="smoke test: 1 dkpy iteration, 20/decade, 200 mu frequencies")
    ap.add_argument("--json", type=Path, default=None, help="also write the measured numbers to this JSON file")
    args = ap.parse_args(argv)
    if args.quick:
        args.dkpy_iterations, args.dkpy_ppd, args.mu_freqs = 1, 20, 200
    maglev_iterations = args.maglev_iterations or args.dkpy_iterations + 1

    os.chdir(ROOT)
    t_start = time.perf_counter()
    results: dict = {}
    header("machine")
    print(f"  {platform.platform()}, python {platform.python_version()}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.2f} (others share this machine: timings are wall clock)")
    print("  " + ", ".join(f"{p} {version(p)}" for p in ("numpy", "scipy", "control", "slycot", "cvxpy", "clarabel", "dkpy")))

    if not args.skip_pipeline:
        header(f"1a. maglev design {SPEC} (library: run_design_file)")
        try:
            stage_pipeline(results)
        except Exception as exc:  # noqa: BLE001 - the bench reports, it does not stop
            report_failure(results, "pipeline", exc)
        header(f"1b. maglev design {SPEC} (CLI, subprocess)")
        try:
            stage_cli(results, args.cli_timeout)
        except Exception as exc:  # noqa: BLE001
            report_failure(results, "cli", exc)

    try:
        spec, gp = load_problem()
    except Exception as exc:  # noqa: BLE001
        report_failure(results, "problem", exc)
        print("  cannot build the beam generalized plant; nothing else to measure")
        return 1
    print(f"\n  beam generalized plant: {gp.system.nstates} states, inputs {gp.input_names}, "
          f"outputs {gp.output_names}, blocks {[b.name for b in gp.structure.blocks]}")

    header("2. dkpy D-K iteration (child process)")
    K_dkpy = None
    try:
        K_dkpy = stage_dkpy_dk(results, gp, args.dkpy_iterations, args.dkpy_ppd, args.dkpy_jobs, args.dkpy_timeout)
    except Exception as exc:  # noqa: BLE001
        report_failure(results, "dkpy_dk", exc)

    header("3. maglev D-K iteration (dk_iteration + verify_controller)")
    K_maglev = None
    try:
        K_maglev = stage_maglev_dk(results, spec, gp, maglev_iterations)
    except Exception as exc:  # noqa: BLE001
        report_failure(results, "maglev_dk", exc)

    header(f"4. re-check on one common grid ({args.grid_points} points + peak neighbourhoods, maglev mu_bounds)")
    from maglev_cli.model.lti import lti_system

    controllers = {"maglev": K_maglev, "dkpy": K_dkpy}
    try:
        controllers["K2 (paper)"] = lti_system(spec.references["K2"], "references.K2")
    except Exception as exc:  # noqa: BLE001
        print("  paper's K2 unavailable: " + error_text(exc))
    stage_recheck(results, gp, controllers, args.grid_points)

    header(f"5. mu bounds alone on {args.mu_freqs} frequencies")
    try:
        stage_mu_timing(results, spec, gp, args.mu_freqs, args.dkpy_jobs, args.mu_timeout)
    except Exception as exc:  # noqa: BLE001
        report_failure(results, "mu_timing", exc)

    header("6. mixed mu on the levitated-ball loop")
    try:
        stage_ball_mu(results, 1000, 100, args.dkpy_jobs, args.mu_timeout)
    except Exception as exc:  # noqa: BLE001
        report_failure(results, "ball_mu", exc)

    header("7. complex mu bounds vs number of scalar blocks (bench/mu_blocks.py)")
    try:
        from mu_blocks import run as run_mu_blocks

        results["mu_blocks"] = run_mu_blocks(dkpy=5, timeout_s=args.mu_timeout)
    except Exception as exc:  # noqa: BLE001
        report_failure(results, "mu_blocks", exc)

    if not args.skip_scaling:
        import dk_scaling
        import hinf_scaling

        header("8. optimal-gamma H-infinity synthesis vs plain SB10AD (bench/hinf_scaling.py)")
        try:
            hinf_scaling.main(["--orders", *map(str, args.scaling_orders)])
        except Exception as exc:  # noqa: BLE001
            report_failure(results, "hinf_scaling", exc)
        header("9. one D-K iteration vs plant order (bench/dk_scaling.py)")
        try:
            dk_scaling.main(["--orders", *map(str, args.scaling_orders)])
        except Exception as exc:  # noqa: BLE001
            report_failure(results, "dk_scaling", exc)

    if not args.skip_spindle:
        header("10. maglev design specs/spindle.yaml (bench/spindle.py: wall and CPU time, target under 2 min)")
        try:
            import spindle as spindle_bench

            results["spindle"] = {k: v for k, v in spindle_bench.run().items() if k != "progress"}
            print(f"  wall {results['spindle']['wall_s']:.1f} s, CPU {results['spindle']['cpu_s']:.1f} s")
        except Exception as exc:  # noqa: BLE001
            report_failure(results, "spindle", exc)

    summary(results)
    total = time.perf_counter() - t_start
    print(f"  bench total {total:.1f} s; load average now {os.getloadavg()[0]:.2f}")
    results["bench_total_s"] = total
    if args.json:
        args.json.write_text(json.dumps(results, indent=2, default=str))
        print(f"  numbers written to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
