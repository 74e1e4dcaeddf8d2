"""Summary rows (one per design and reference) for the terminal table."""

from __future__ import annotations

from maglev_cli.studies import STUDIES
from maglev_cli.results import RunResult, VerificationResult
from maglev_cli.verification.requirements import failed_checks, verdict_words
from maglev_cli.verification.worstcase import summary_line


def verification_row(name: str, v: VerificationResult) -> dict:
    """The analysis columns of a summary row."""
    return {
        "name": name,
        "mu_peak": v.mu_peak,
        "mu_lower_peak": v.mu_lower_peak,
        "gap_pct": round(100.0 * v.gap_at_peak, 2) if v.closed_loop_stable else None,
        "mu_peak_omega": v.mu_peak_omega,
        "stable": v.closed_loop_stable,
        "rs_peak": float(v.rs_upper.max()) if v.rs_upper is not None and v.closed_loop_stable else None,
        "np_peak": float(v.np_sigma.max()) if v.np_sigma is not None and v.closed_loop_stable else None,
        "complex_peak": float(v.complex_upper.max()) if v.complex_upper is not None and v.closed_loop_stable else None,
    }


def run_summary_rows(run: RunResult) -> list[dict]:
    """Per design: method, gamma, mu peak and bounds, controller orders, wall time; then references."""
    rows = []
    for d in run.designs:
        best = d.verification.get("full")
        row = verification_row(d.name, best) if best is not None else {"name": d.name}
        orders = [d.controller.nstates, d.reduced.nstates if d.reduced is not None else None,
                  d.discrete.nstates if d.discrete is not None else None]
        row.update(
            method=d.method,
            gamma=float(d.gamma),
            orders="/".join("-" if o is None else str(o) for o in orders),
            time_s=run.stage_times.get(f"design_{d.name}"),
            verdict=_verdict_cell(d.verdict),
        )
        rows.append(row)
        for level in ("reduced", "discrete"):
            if level in d.verification:
                sub = verification_row(f"  {d.name} ({level})", d.verification[level])
                sub["verdict"] = _verdict_cell([c for c in d.verdict if c.level == level])
                rows.append(sub)
    for name in run.failures:
        rows.append({"name": name, "method": "FAILED", "verdict": "FAILED"})
    for r in run.references:
        row = verification_row(r.name, r.verification)
        red = getattr(r, "reduced", None)
        row.update(method="reference", orders=f"{r.controller.nstates}/{red.nstates if red is not None else '-'}/"
                                              f"{r.discrete.nstates if r.discrete is not None else '-'}")
        rows.append(row)
        if getattr(r, "reduced_verification", None) is not None:
            rows.append(verification_row(f"  {r.name} (reduced)", r.reduced_verification))
        if r.discrete_verification is not None:
            rows.append(verification_row(f"  {r.name} (discrete)", r.discrete_verification))
    for study in STUDIES:  # e.g. D-K against D-G-K, when the spec has both
        rows += study.summary_rows(run)
    return rows


def _verdict_cell(checks) -> str:
    """``pass`` when every check passed, else ``FAIL (n)``."""
    n = len(failed_checks(checks))
    return "pass" if n == 0 else f"FAIL ({n})"


def verdict_lines(run: RunResult) -> list[str]:
    """One line per design: its verdict in words (``dk: met``, ``hinf: robust performance not met (...)``).

    Parameters
    ----------
    run : RunResult
        The finished run.

    Returns
    -------
    list of str
    """
    return [f"{d.name}: {verdict_words(d.verdict)}" for d in run.designs]


def worst_case_lines(run: RunResult) -> list[str]:
    """One line per design (and reference) and verified level: the worst-case analysis in words.

    Parameters
    ----------
    run : RunResult
        The finished run.

    Returns
    -------
    list of str
        E.g. ``dk (full): tolerates 135 % of the modelled uncertainty (...); worst-case gain 0.82-0.84 ...``.
    """
    return [f"{d.name} ({level}): {summary_line(w)}" for d in (*run.designs, *run.references)
            for level, w in d.worst_case.items()]


def run_passed(run: RunResult) -> bool:
    """Whether every requirement of every design passed.

    Parameters
    ----------
    run : RunResult
        The finished run.

    Returns
    -------
    bool
    """
    return all(c.passed for d in run.designs for c in d.verdict)


def _ms(x) -> float | None:
    return None if x is None or x != x else 1e3 * float(x)


def simulation_rows(run: RunResult) -> list[dict]:
    """One row per stored simulation: stability and step metrics (times in ms)."""
    rows = []
    for d in run.designs:
        for case, sim in d.simulations.items():
            a = sim.attrs
            os_ = a.get("overshoot")
            rows.append({
                "design": d.name, "case": case, "stable": bool(a.get("stable", False)),
                # A disturbance response has a peak (in the output's unit), not an overshoot.
                "overshoot_pct": None if os_ is None or os_ != os_ or a.get("kind") == "disturbance"
                else 100.0 * float(os_),
                "peak": a.get("peak"), "rise_ms": _ms(a.get("rise_time")), "settling_ms": _ms(a.get("settling_time")),
            })
    return rows


def sweep_rows(sw) -> list[dict]:
    """One row per sweep run."""
    rows = []
    for r in sw.rows:
        changed = r["varied"] if r["varied"] in ("base", "grid") else f"{r['varied']} = {r['values'][r['varied']]:g}"
        rows.append({
            "run": r["run"], "changed": changed, "gamma": r.get("gamma"),
            "overshoot_pct": 100.0 * r["overshoot"] if r.get("ok") else None,
            "rise_ms": _ms(r.get("rise_time")), "settling_ms": _ms(r.get("settling_time")),
            "status": "ok" if r.get("ok") else r.get("error", "failed")[:60],
        })
    return rows
