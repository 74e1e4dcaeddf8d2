"""Assemble the self-contained HTML report from a result file.

The report reads only the HDF5 file (via :mod:`maglev_cli.artifacts.read`) and recomputes the
loop functions and closed-loop poles from the stored plant and controllers,
so it can be rebuilt without the pipeline (``maglev report RESULT.h5``) and
doubles as an independent check of the stored verification flags.
"""

from __future__ import annotations

import logging
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from maglev_cli.errors import MaglevError, ModelError
from maglev_cli.report import figures as fig
from maglev_cli.report.freqresp import (closed_loop_a_matrix, default_grid, loop_functions, max_singular_value,
    state_space_frequency_response)
from maglev_cli.report.html_render import CSS, anchor, esc, figure, fmt, meta_list, note, table
from maglev_cli.artifacts.outdir import umask_mode
from maglev_cli.artifacts.read import StateSpaceData, read_result
from maglev_cli.results import RequirementCheck
from maglev_cli.verification.requirements import verdict_words
from maglev_cli.report.montecarlo import monte_carlo_html
from maglev_cli.report.worstcase import worst_case_html

log = logging.getLogger(__name__)

SUMMARY_COLUMNS = {  # key of report_summary_rows -> column header
    "name": "name", "kind": "kind", "method": "method", "gamma": "gamma",
    "mu_peak": "mu peak (upper)", "mu_lower_peak": "mu lower (peak)", "gap_percent": "gap [%]",
    "mu_peak_omega": "at [rad/s]", "closed_loop_stable": "closed loop stable",
    "order_full": "order full", "order_reduced": "order reduced",
    "order_discrete": "order discrete", "dt": "dt [s]",
}
MAX_SWEEP_ROWS = 500


def _number(value):
    """A float from a stored attribute, None when absent or not numeric."""
    if isinstance(value, bool) or value is None:
        return None
    try:
        return float(value)
    except (TypeError, ValueError):
        return None


def _summary_row(design) -> dict:
    """Summary columns of one design or reference (see :func:`report_summary_rows`)."""
    ver = design.verification.get("full")
    attrs = ver.attrs if ver is not None else {}
    curves = ver.curves if ver is not None else {}
    mu_peak = _number(attrs.get("mu_peak"))
    peak_omega = _number(attrs.get("mu_peak_omega"))
    mu_lower = _number(attrs.get("mu_lower_peak"))
    upper = curves.get("mu_upper")
    if upper is not None and upper.size and np.isfinite(upper).any():
        i_peak = int(np.nanargmax(upper))
        mu_peak = float(upper[i_peak]) if mu_peak is None else mu_peak
        peak_omega = float(ver.omega[i_peak]) if peak_omega is None else peak_omega
    lower = curves.get("mu_lower")
    if mu_lower is None and lower is not None and np.isfinite(lower).any():
        mu_lower = float(np.nanmax(lower))
    if mu_peak is None:
        mu_peak = _number(design.attrs.get("mu_peak"))
    gap = None
    if mu_peak is not None and mu_lower is not None and mu_peak > 0:
        # Relative gap between the bounds of the peak: 100 (upper - lower) / upper.
        gap = 100.0 * (mu_peak - mu_lower) / mu_peak
    stable = attrs.get("closed_loop_stable")
    ctrl = design.controllers
    reduced = ctrl.get("reduced")
    discrete = ctrl.get("discrete")
    return {
        "name": design.name,
        "kind": design.kind,
        "method": design.attrs.get("method"),
        "gamma": _number(design.attrs.get("gamma")),
        "mu_peak": mu_peak,
        "mu_lower_peak": mu_lower,
        "gap_percent": gap,
        "mu_peak_omega": peak_omega,
        "closed_loop_stable": None if stable is None else bool(stable),
        "order_full": ctrl["full"].n_states if "full" in ctrl else None,
        "order_reduced": (int(reduced.attrs.get("order", reduced.n_states))
                          if reduced is not None else None),
        "order_discrete": discrete.n_states if discrete is not None else None,
        "dt": _number(discrete.dt) if discrete is not None else None,
    }


def report_summary_rows(h5_path) -> list[dict]:
    """Summary table of a result file, one dict per design then per reference.

    Parameters
    ----------
    h5_path : str or pathlib.Path
        Result file written by the pipeline.

    Returns
    -------
    list of dict
        Keys as in ``SUMMARY_COLUMNS``: ``name``, ``kind`` ("design" or
        "reference"), ``method``, ``gamma``, ``mu_peak`` (upper bound peak of
        the full-order verification), ``mu_lower_peak`` (stored lower bound at
        the peak), ``gap_percent`` (100 (upper - lower) / upper),
        ``mu_peak_omega``, ``closed_loop_stable``, ``order_full``,
        ``order_reduced``, ``order_discrete``, ``dt``. Absent values are None.
    """
    result = read_result(h5_path)
    return [_summary_row(d) for d in result.designs + result.references]


def _header(result) -> str:
    a = result.attrs
    title = a.get("spec_name", result.path.stem)
    known = ["spec_name", "created_utc", "maglev_version", "spec_sha256"]
    pairs = [(k, a.get(k, "unknown")) for k in known]
    pairs += [(k, v) for k, v in sorted(a.items()) if k not in known]
    pairs.append(("result file", result.path.name))
    parts = [f"<h1>maglev report: {esc(title)}</h1>", meta_list(pairs)]
    if result.spec_yaml is not None:
        parts.append(f"<details><summary>Spec YAML as run</summary><pre>{esc(result.spec_yaml)}</pre></details>")
    else:
        parts.append(note("The file stores no spec text (/spec_yaml absent)."))
    for problem in result.problems:
        parts.append(note(f"Problem reading the file: {problem}"))
    for name, message in result.failures.items():
        parts.append(note(f"Design {name} failed: {message}"))
    return "\n".join(parts)


def _verdict_banner(result) -> str:
    """The requirements' verdict of every design, first thing on the page (files without verdicts: nothing)."""
    judged = [d for d in result.designs if d.verdict is not None]
    if not judged:
        return ""
    failed = [d for d in judged if not d.verdict.passed]
    if not failed:
        return ('<div class="verdict pass" style="border:2px solid #2a7;padding:0.6em;margin:0.8em 0">'
                f"<strong>All requirements met</strong> ({len(judged)} design{'s' if len(judged) > 1 else ''}, "
                f"{sum(len(d.verdict.entries) for d in judged)} checks).</div>")
    items = "".join(
        f"<li><strong>{esc(d.name)}</strong>: {esc(verdict_words([RequirementCheck(**e) for e in d.verdict.entries]))}</li>"
        for d in failed)
    return ('<div class="verdict fail" style="border:2px solid #c33;padding:0.6em;margin:0.8em 0">'
            f"<strong>Requirements not met</strong> by {len(failed)} of {len(judged)} designs:<ul>{items}</ul></div>")


def _summary_section(result) -> str:
    rows = [_summary_row(d) for d in result.designs + result.references]
    if not rows:
        return "<h2>Summary</h2>" + note("The file stores no designs and no references.")
    shown = [{**r, "gap_percent": _gap_text(r["mu_peak"], r["mu_lower_peak"])} for r in rows]
    body = table(list(SUMMARY_COLUMNS.values()), [[r[k] for k in SUMMARY_COLUMNS] for r in shown])
    return ("<h2>Summary</h2>" + body +
            "<p>mu values are from the full-order verification; the gap is "
            "100 (upper - lower) / upper of the peak.</p>")


def _iterations_html(design, dpi, blocks=()) -> str:
    if not design.iterations:
        return ""
    columns = [("gamma", "gamma"), ("mu_peak", "mu peak (upper)"), ("mu_lower_peak", "mu lower"),
               ("mu_peak_omega", "at [rad/s]"), ("d_order", "D orders per block"),
               ("controller_order", "K order"), ("time_s", "time [s]")]
    rows = [[it.k] + [it.attrs.get(k) for k, _ in columns] for it in design.iterations]
    parts = ["<h3>D-K iterations</h3>", table(["k"] + [h for _, h in columns], rows)]
    png = fig.iterations_figure(design.iterations, f"{design.name}: mu per D-K iteration", dpi)
    if png:
        parts.append(figure(png, f"Design {design.name}: upper bound of mu (solid) and lower bound "
                            "(dashed, a darker shade of the same colour) over frequency after each D-K iteration k; the dotted line is 1.",
                            f"mu per iteration of {design.name}"))
    names = tuple(blocks)
    png = fig.dscales_figure(design.iterations, names, f"{design.name}: D scalings per D-K iteration", dpi)
    if png:
        parts.append(figure(png, f"Design {design.name}: the D scalings each K step used (iteration k, fitted "
                            "to the upper bound's scalings of iteration k - 1; D-G-K steps: the D data at the "
                            "realized G and level beta): the frequency-wise data "
                            "(dots, normalized by the last block's) and the magnitude of the fitted stable, "
                            "minimum-phase D(s) (line). Stored in iterations/<k>/dscales/.",
                            f"D scalings of {design.name}"))
    png = fig.gscales_figure(design.iterations, names, f"{design.name}: G scalings per D-G-K step", dpi)
    if png:
        parts.append(figure(png, f"Design {design.name}: the G scalings of each D-G-K step on the real blocks, "
                            "as realized by the fitted stable [p; q] systems (|p|^2 = 1/(1 + g^2), q = -j g p). "
                            "Stored in iterations/<k>/dscales/g_fit.", f"G scalings of {design.name}"))
    return "".join(parts)

def _gap_text(up, lo):
    """The relative gap of the bounds in percent, readably: '< 0.001' below what the numbers resolve."""
    if up is None or lo is None or not up or not np.isfinite(up) or not np.isfinite(lo):
        return None
    gap = 100.0 * (up - lo) / up
    return "< 0.001" if abs(gap) < 1e-3 else gap


def _verification_html(design, dpi) -> str:
    if not design.verification:
        if str(design.method or "").startswith("loop_shaping"):
            return ("<p>No mu verification: the spec gives this loop-shaping design no uncertainty structure; its robustness "
                    "is the stability margin epsilon_max above, the margins and the loop functions.</p>")
        return note(f"No verification stored for {design.name}.")
    rows = []
    for level, ver in design.verification.items():
        a = ver.attrs
        up, lo = _number(a.get("mu_peak")), _number(a.get("mu_lower_peak"))
        rows.append([level, up, lo, _gap_text(up, lo), _number(a.get("mu_peak_omega")), _number(a.get("rs_peak")),
                     _number(a.get("np_peak")), _number(a.get("complex_mu_peak")), a.get("closed_loop_stable"),
                     _number(a.get("closed_loop_max_real_pole")), None if ver.omega is None else int(ver.omega.size)])
    parts = ["<h3>Mu verification</h3>",
             table(["level", "mu peak (upper)", "mu lower (peak)", "gap [%]", "at [rad/s]", "RS mu (upper)",
                    "NP sigma_max", "complex mu", "closed loop stable", "max Re(pole) [1/s]", "grid points"], rows)]
    png = fig.mu_verification_figure(design.verification, f"{design.name}: mu bounds", dpi)
    if png:
        levels = ", ".join(design.verification)
        parts.append(figure(png, f"{design.name}: structured singular value over frequency for the verified "
                            f"controllers ({levels}; colours: full blue, reduced orange, discrete green). Upper "
                            "bounds solid, lower bounds dashed; robust performance (the whole structure), robust "
                            "stability (the uncertainty blocks alone) and nominal performance on separate panels, "
                            "the dotted line at 1 (below 1: the property holds for every admissible "
                            "perturbation). The last panel is the unscaled largest singular value of the closed "
                            "loop, which is not a robustness measure.", f"mu bounds of {design.name}"))
    return "".join(parts)

METRIC_COLUMNS = [  # simulation attr -> (header, scale): times in ms
    ("stable", "stable", None), ("kind", "response to", None), ("overshoot", "overshoot [%]", 100.0),
    ("peak", "peak", None), ("peak_time", "peak time [ms]", 1e3), ("rise_time", "rise time [ms]", 1e3),
    ("settling_time", "settling time [ms]", 1e3), ("final_value", "final value", None),
]


def _metric_cell(sim, key, scale, unit):
    value = sim.attrs.get(key)
    if key == "overshoot" and sim.attrs.get("kind") == "disturbance":
        return None  # a disturbance response has a peak, not an overshoot
    if isinstance(value, bool) or value is None or scale is None:
        if key in ("peak", "final_value") and isinstance(value, float):
            return f"{value:.4g} {unit}".strip()
        return value
    number = _number(value)
    return None if number is None or not np.isfinite(number) else number * scale


def _simulation_html(design, dpi, names=None) -> str:
    if not design.simulations:
        return ""
    names = names or {}
    out_names, in_names = names.get("outputs", ()), names.get("inputs", ())
    out_units, in_units = names.get("output_units", ()), names.get("input_units", ())
    parts = ["<h3>Time responses</h3>"]
    # One figure per plant case (cases are named <level>_<plant case>): the controller levels overlaid.
    groups: dict[str, list] = {}
    for s_ in design.simulations:
        level, _, case = s_.case.partition("_")
        key = case if level in ("full", "reduced", "discrete") and case else s_.case
        groups.setdefault(key, []).append(s_)
    for case, sims in groups.items():
        png = fig.time_response_figure(sims, f"{design.name}: {case}", dpi, out_names, in_names, out_units,
                                       in_units)
        if png:
            levels = ", ".join(s_.case.split("_", 1)[0] for s_ in sims)
            parts.append(figure(png, f"{design.name}, case {case}: plant outputs y (top) and control inputs u "
                                f"(bottom) against time for the {levels} controllers; line style is the "
                                "controller (full solid, reduced dashed, discrete dotted), colour the channel "
                                "(one channel: the controller).",
                                f"time responses of {design.name} ({case})"))
    unit = out_units[0] if out_units and len(set(out_units)) == 1 else ""
    rows = [[s_.case] + [_metric_cell(s_, k, sc, unit) for k, _, sc in METRIC_COLUMNS] for s_ in design.simulations]
    parts.append(table(["case"] + [h for _, h, _ in METRIC_COLUMNS], rows,
                       caption="step metrics of the metrics output (a disturbance response has a peak, no overshoot)"))
    return "".join(parts)

def _hsv_html(design, dpi) -> str:
    if design.hsv is None:
        return ""
    reduced = design.controllers.get("reduced")
    order = reduced.attrs.get("order", reduced.n_states) if reduced is not None else None
    # loop-shaping reductions (post/loopshape_reduction.py): the shaped-plant part's values against its own
    # order, or the implemented controller's closed-loop weighted values
    part = reduced.attrs.get("part") if reduced is not None else None
    if part == "shaped":
        order = reduced.attrs.get("core_order", order)
    what = ("closed-loop weighted Hankel singular values of the implemented controller" if part == "implemented"
            else "Hankel singular values of the shaped-plant controller (weights outside)" if part == "shaped"
            else "Hankel singular values of the full-order controller")
    png = fig.hsv_figure(design.hsv, order, f"{design.name}: Hankel singular values", dpi)
    if not png:
        return note(f"{design.name}: the stored Hankel singular values are not positive and finite.")
    method = reduced.attrs.get("method", "unknown") if reduced is not None else "unknown"
    return ("<h3>Model reduction</h3>" +
            figure(png, f"{design.name}: {what} "
                   f"(log scale); reduction method {method}, kept order {fmt(order)} (dashed line).",
                   f"Hankel singular values of {design.name}"))


ATTR_LABELS = {  # design attribute -> (label, unit); attributes not listed are shown under their own name
    "method": ("method", ""), "gamma": ("gamma (H-infinity level of the final K step)", ""),
    "gamma_optimal": ("optimal gamma", ""), "gamma_min": ("gamma_min (loop shaping)", ""),
    "epsilon_max": ("epsilon_max = 1 / gamma_min", ""), "closed_loop_norm": ("closed-loop H-infinity norm", ""),
    "first_gamma": ("gamma of the first K step", ""), "best_iteration": ("best iteration", ""),
    "n_iterations": ("iterations run", ""), "mu_peak": ("mu peak of the best iteration", ""),
    "scalings": ("scalings", ""), "rho": ("rho (model-matching weight)", ""),
    "model_matching_error": ("model-matching error", ""), "description": ("description", ""),
    "nonlinear_disturbance_force": ("nonlinear runs: step force", "N"),
    "nonlinear_disturbance_voltage": ("nonlinear runs: equivalent coil voltage", "V"),
}
for _level in ("full", "reduced", "discrete"):  # the nonlinear ball's stable range of gaps (studies/ball_nonlinear)
    ATTR_LABELS[f"gap_range_{_level}_low"] = (f"stable gap range ({_level}): low end", "m")
    ATTR_LABELS[f"gap_range_{_level}_high"] = (f"stable gap range ({_level}): high end", "m")
    ATTR_LABELS[f"gap_range_{_level}_limited"] = (f"stable gap range ({_level}): stopped at the search limit", "")
SENTINELS = {"first_gamma": {-1: "optimal (gamma_opt (1 + gamma_margin))"}}
SCALINGS_WORDS = {"d": "d (D-K: D fitted, real blocks as complex)", "dg": "dg (D-G-K: D and G fitted)"}


def _attr_value(key, value) -> str:
    """A design attribute as text: sentinels in words, arrays abbreviated (the file has them whole)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool) and value in SENTINELS.get(key, {}):
        return SENTINELS[key][value]
    if key == "scalings":
        return SCALINGS_WORDS.get(value, value)
    if isinstance(value, (list, tuple)):
        arr = np.asarray(value, dtype=object)
        if arr.ndim > 1 or len(value) > 6:
            shape = "x".join(str(n) for n in np.shape(value))
            return f"array {shape} (in the result file)"
    return fmt(value)


def _attrs_html(design) -> str:
    """The design's attributes as a two-column table with readable labels; stage times in their own line."""
    attrs = {k: v for k, v in design.attrs.items() if k != "messages"}
    times = {k[len("time_"):-2]: v for k, v in attrs.items() if k.startswith("time_") and k.endswith("_s")}
    rows = []
    for key in sorted((k for k in attrs if k not in {f"time_{t}_s" for t in times}),
                      key=lambda k: (k not in ATTR_LABELS, list(ATTR_LABELS).index(k) if k in ATTR_LABELS else 0, k)):
        label, unit = ATTR_LABELS.get(key, (key.replace("_", " "), ""))
        rows.append([f"{label} [{unit}]" if unit else label, _attr_value(key, attrs[key])])
    parts = [table(["setting or result", "value"], rows)] if rows else []
    if times:
        parts.append("<p>stage times: " + esc(", ".join(f"{k} {fmt(_number(v))} s" for k, v in times.items()))
                     + "</p>")
    return "".join(parts)


def _margins_html(design, dpi) -> str:
    if not design.margins:
        return ""
    rows, sim_rows = [], []
    for level, m in design.margins.items():
        if not m.closed_loop_stable:
            rows.append([level, "-", "-", "nominal closed loop unstable: no margins", None, None, None, None, None,
                         None, None])
            continue
        for lm in m.loops:
            gm_db = 20 * np.log10(lm.gain_margin) if np.isfinite(lm.gain_margin) and lm.gain_margin > 0 else None
            rows.append([level, lm.point, lm.name, _finite(lm.gain_margin), gm_db, _finite(lm.phase_crossover),
                         _finite(lm.phase_margin), _finite(lm.gain_crossover), lm.disk_alpha,
                         _gain_range(lm.disk_gain_low, lm.disk_gain_high), lm.disk_phase])
        for sm in m.simultaneous:
            sim_rows.append([level, sm.point, sm.alpha_lower, _finite(sm.alpha_upper),
                             _gain_range(sm.gain_low, sm.gain_high), sm.phase, sm.omega])
    parts = ["<h3>Stability margins</h3>",
             table(["level", "at plant", "channel", "gain margin", "gain margin [dB]", "phase crossover [rad/s]",
                    "phase margin [deg]", "gain crossover [rad/s]", "disk margin alpha", "disk gain range",
                    "disk phase [+- deg]"], rows,
                   caption="loop at a time: one channel broken, the others closed (no crossover: none)")]
    if sim_rows:
        parts.append(table(["level", "at plant", "disk margin alpha (guaranteed)", "alpha (upper limit)",
                            "gain range", "phase [+- deg]", "at [rad/s]"], sim_rows,
                           caption="simultaneous disk margin: every channel at that point varies at once"))
    parts.append("<p>Gain margins below 1 (negative dB) are the factor by which the loop gain may fall (an "
                 "open-loop unstable plant needs a minimum gain). The balanced disk margin alpha = 1 / max |S - 1/2| "
                 "(Seiler, Packard and Gahinet 2020) guarantees stability for simultaneous gain and phase changes "
                 "inside the disk: the gain range and phase shown.</p>")
    return "".join(parts)


def _finite(x):
    return float(x) if x is not None and np.isfinite(x) else None


def _gain_range(lo, hi) -> str:
    hi_text = "inf" if not np.isfinite(hi) else f"{hi:.3g}"
    return f"{lo:.3g} .. {hi_text} ({20 * np.log10(lo):.1f} .. {'inf' if not np.isfinite(hi) else f'{20 * np.log10(hi):.1f}'} dB)" if lo > 0 else f"0 .. {hi_text}"


def _bode_html(design, dpi) -> str:
    ctrls = {lvl: c for lvl, c in design.controllers.items()}
    if not ctrls:
        return ""
    poles = [c.poles() for c in ctrls.values() if c.dt is None]
    omega = default_grid(poles or [np.zeros(0)], n_points=500)
    responses = {}
    for level, c in ctrls.items():
        if c.dt is None:
            responses[level] = (omega, state_space_frequency_response(c.A, c.B, c.C, c.D, omega))
        else:
            w = omega[omega < np.pi / float(c.dt)]
            responses[level] = (w, _discrete_response(c, w))
    png = fig.controller_bode_figure(omega, responses, f"{design.name}: controller frequency response", dpi)
    if not png:
        return ""
    return ("<h3>Controller</h3>" +
            figure(png, f"{design.name}: magnitude and phase of the stored controllers overlaid (full solid, "
                   "reduced dashed, discrete dotted up to its Nyquist frequency): what reduction and "
                   "discretization changed. A MIMO controller shows its largest (thick) and smallest (thin) "
                   "singular values and the phase of its (1, 1) entry.", f"controller Bode plot of {design.name}"))


def _discrete_response(c, omega) -> np.ndarray:
    """``C (z I - A)^-1 B + D`` at ``z = exp(j omega dt)``."""
    z = np.exp(1j * omega * float(c.dt))
    n = c.n_states
    if n == 0:
        return np.repeat(c.D[:, :, None].astype(complex), omega.size, axis=2)
    X = np.linalg.solve(z[:, None, None] * np.eye(n)[None] - c.A[None], np.broadcast_to(c.B, (z.size,) + c.B.shape))
    return np.moveaxis(c.C[None] @ X + c.D[None], 0, -1)


def _design_section(design, dpi, context=None) -> str:
    context = context or {}
    label = "Design" if design.kind == "design" else "Reference"
    parts = [f'<h2 id="{anchor(design.kind, design.name)}">{label} {esc(design.name)}</h2>']
    parts.append(_attrs_html(design))
    messages = design.attrs.get("messages")
    if messages:
        # Messages of the design stage (warnings, notes) are shown in full, one per item.
        items = messages if isinstance(messages, list) else [messages]
        parts.append("<ul>" + "".join(f"<li>{esc(m)}</li>" for m in items) + "</ul>")
    parts += [note(f"Problem reading {design.name}: {p}") for p in design.problems]
    orders = [[lvl, c.n_states, c.D.shape[1], c.D.shape[0], c.dt] for lvl, c in design.controllers.items()]
    if orders:
        parts.append(table(["controller", "states", "inputs", "outputs", "dt [s]"], orders))
    else:
        parts.append(note(f"No controller stored for {design.name}."))
    sections = [("iterations", lambda: _iterations_html(design, dpi, context.get("blocks", ()))),
                ("verification", lambda: _verification_html(design, dpi)),
                ("margins", lambda: _margins_html(design, dpi)),
                ("worst case", lambda: worst_case_html(design)),
                ("controller", lambda: _bode_html(design, dpi)),
                ("simulation", lambda: _simulation_html(design, dpi, context)),
                ("reduction", lambda: _hsv_html(design, dpi)),
                ("monte carlo", lambda: monte_carlo_html(design, dpi))]
    for name, section in sections:
        try:
            parts.append(section())
        except (MaglevError, ValueError, np.linalg.LinAlgError) as exc:  # a malformed optional group: say so, go on
            log.warning("report: %s of %s skipped: %s", name, design.name, exc)
            parts.append(note(f"Section {name} skipped for {design.name}: {exc}"))
    return "\n".join(parts)


def _feedback_part(ctrl, n_y: int):
    """The feedback part of a stored controller in the e = r - y convention.

    A two-degree-of-freedom controller takes ``[r; y]`` (``u = K [r; y]``, its own signs): its y columns,
    negated, are the feedback controller the loop functions need. A one-degree-of-freedom one is returned as is.
    """
    n_in = ctrl.B.shape[1] if ctrl.n_states else ctrl.D.shape[1]
    if not n_y or n_in <= n_y:
        return ctrl
    n_r = n_in - n_y
    return StateSpaceData(ctrl.A, -ctrl.B[:, n_r:], ctrl.C, -ctrl.D[:, n_r:], ctrl.attrs)


def _context(result) -> dict:
    """What every design section needs from the file: plant signal names and units, block names."""
    attrs = result.plant.attrs if result.plant is not None else {}
    gp = result.generalized_plant
    blocks = tuple(b.name for b in gp.structure.blocks) if gp is not None and gp.structure is not None else ()

    def names(key):
        value = attrs.get(key)
        return tuple(str(v) for v in value) if isinstance(value, (list, tuple)) else ()

    return {"outputs": names("output_names"), "inputs": names("input_names"), "output_units": names("output_units"),
            "input_units": names("input_units"), "blocks": blocks}


def _loop_section(result, dpi) -> str:
    head = "<h2 id=\"loop-functions\">Loop functions</h2>"
    n_y = result.plant.D.shape[0] if result.plant is not None else 0
    controllers = [(f"{d.kind} {d.name}", _feedback_part(d.controllers["full"], n_y), d.verification.get("full"))
                   for d in result.designs + result.references
                   if "full" in d.controllers and d.controllers["full"].dt is None]
    if result.plant is None:
        return head + note("No nominal plant stored (/plant/nominal absent): loop functions not computed.")
    if not controllers:
        return head + note("No continuous-time full-order controller stored: loop functions not computed.")
    plant = result.plant
    if plant.dt is not None:
        return head + note("The stored nominal plant is discrete-time: loop functions not computed.")
    omega = default_grid([plant.poles()] + [c.poles() for _, c, _ in controllers])
    ver_omegas = [v.omega for d in result.designs + result.references
                  for v in d.verification.values() if v.omega is not None and np.any(v.omega > 0)]
    if ver_omegas:
        lo = min(float(w[w > 0].min()) for w in ver_omegas)
        hi = max(float(w.max()) for w in ver_omegas)
        omega = np.unique(np.concatenate([omega, np.logspace(np.log10(lo), np.log10(hi), 200)]))
    parts, mags, rows = [head], {}, []
    G = state_space_frequency_response(plant.A, plant.B, plant.C, plant.D, omega)
    for label, ctrl, ver in controllers:
        try:
            K = state_space_frequency_response(ctrl.A, ctrl.B, ctrl.C, ctrl.D, omega)
            funcs = loop_functions(G, K)
            poles = np.linalg.eigvals(closed_loop_a_matrix(plant, ctrl))
        except ModelError as exc:
            parts.append(note(f"{label}: loop functions not computed: {exc}"))
            continue
        mags[label] = {k: max_singular_value(v) for k, v in funcs.items()}
        max_re = float(poles.real.max()) if poles.size else None
        recomputed = None if max_re is None else max_re < 0
        stored = ver.attrs.get("closed_loop_stable") if ver is not None else None
        stored = None if stored is None else bool(stored)
        if stored is not None and recomputed is not None and stored != recomputed:
            parts.append(note(f"{label}: the stored flag closed_loop_stable = {stored} disagrees with "
                              f"the closed-loop poles recomputed from the stored matrices "
                              f"(max real part {max_re:.4g}); check the plant and controller stored."))
        i_s, i_t = int(np.argmax(mags[label]["S"])), int(np.argmax(mags[label]["T"]))
        rows.append([label, ctrl.n_states, stored, recomputed, max_re,
                     20 * np.log10(mags[label]["S"][i_s]), float(omega[i_s]),
                     20 * np.log10(mags[label]["T"][i_t]), float(omega[i_t])])
    if rows:
        parts.append(table(["controller", "states", "closed loop stable (stored)",
                            "closed loop stable (recomputed)",
                            "max Re(closed-loop pole)", "peak |S| [dB]", "at omega",
                            "peak |T| [dB]", "at omega"], rows))
    png = fig.loop_functions_figure(omega, mags, dpi)
    if png:
        parts.append(figure(png, "Largest singular value (dB) over frequency of the output sensitivity "
                            "(for a two-degree-of-freedom controller taking [r; y]: its feedback part, the y columns) "
                            "S = (I + G K)^-1, of S G (disturbance at the plant input to output), of K S "
                            "(noise/reference to control input) and of the complementary sensitivity "
                            "T = G K S, for every stored full-order controller and reference, computed "
                            "from the stored nominal plant and controller matrices.",
                            "loop functions"))
    return "\n".join(parts)


SWEEP_HEADERS = {  # stored column -> (header, scale)
    "run": ("run", None), "varied": ("changed", None), "gamma": ("gamma", None),
    "overshoot": ("overshoot [%]", 100.0), "rise_time": ("rise time [ms]", 1e3),
    "settling_time": ("settling time [ms]", 1e3), "peak": ("peak", None), "stable": ("stable", None),
    "ok": ("ran", None), "error": ("error", None),
}


def _sweep_cell(column, value):
    scale = SWEEP_HEADERS.get(column, (None, None))[1]
    if scale is not None and isinstance(value, (int, float)) and not isinstance(value, bool):
        return None if not np.isfinite(value) else value * scale
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def _sweeps_section(result) -> str:
    if not result.sweeps:
        return ""
    parts = ["<h2 id=\"sweeps\">Parameter sweeps</h2>"]
    for sweep in result.sweeps:
        parts.append(f"<h3>{esc(sweep.name)}</h3>")
        parts += [note(f"Sweep {sweep.name}: {p}") for p in sweep.problems]
        if sweep.effects:
            keys = list(sweep.effects[0])
            heads = [f"spread of {k.replace('_', ' ')}" if f"{k}_effect" in keys else k.replace("_", " ")
                     for k in keys]
            parts.append(table(heads,
                               [[e[k] for k in keys] for e in sweep.effects],
                               caption="effect of each parameter: spread of the metric over the parameter's range, "
                                       "relative to its largest value (none < 2 %, small < 10 %, effect < 30 %, "
                                       "large above)"))
        if sweep.columns:
            rows = sweep.rows[:MAX_SWEEP_ROWS]
            headers = [SWEEP_HEADERS.get(c, (c, None))[0] for c in sweep.columns]
            parts.append(table(headers, [[_sweep_cell(c, v) for c, v in zip(sweep.columns, row)] for row in rows],
                               caption="one row per run (run 0: the base spec); swept values as set"))
            if len(sweep.rows) > MAX_SWEEP_ROWS:
                parts.append(note(f"Showing the first {MAX_SWEEP_ROWS} of {len(sweep.rows)} rows."))
    return "\n".join(parts)


@dataclass(frozen=True)
class ReportSection:
    """A section contributed from outside the core report (a study's, :mod:`maglev_cli.studies`).

    ``anchor`` and ``nav_label`` give its entry in the navigation ("" for none);
    ``placement`` is ``"summary"`` (right after the summary table) or ``"end"``.
    """

    html: str
    anchor: str = ""
    nav_label: str = ""
    placement: str = "end"


SectionSource = Callable[[object, int], "ReportSection | None"]


def _nav(result, extra: Sequence[ReportSection]) -> str:
    items = [f'<li><a href="#{anchor(d.kind, d.name)}">{esc(d.kind)} {esc(d.name)}</a></li>'
             for d in result.designs + result.references]
    items.append('<li><a href="#loop-functions">loop functions</a></li>')
    if result.sweeps:
        items.append('<li><a href="#sweeps">parameter sweeps</a></li>')
    items += [f'<li><a href="#{esc(s.anchor)}">{esc(s.nav_label)}</a></li>' for s in extra if s.anchor]
    return "<nav><ul>" + "".join(items) + "</ul></nav>"


def render_report(h5_path, dpi: int = 200, sections: Sequence[SectionSource] = ()) -> str:
    """The report of a result file as one HTML string (see :func:`build_report`).

    Parameters
    ----------
    h5_path : str or pathlib.Path
        Result file written by the pipeline.
    dpi : int
        Resolution of the embedded figures.
    sections : sequence of callables
        Extra sections (the studies'): each is called with the read result and
        ``dpi`` and returns a :class:`ReportSection` or None.

    Returns
    -------
    str
        The whole HTML page.
    """
    result = read_result(h5_path)
    extra = [s for s in (source(result, dpi) for source in sections) if s is not None and s.html]
    title = esc(result.attrs.get("spec_name", result.path.stem))
    parts = [_header(result), _verdict_banner(result), _nav(result, extra), _summary_section(result)]
    parts += [s.html for s in extra if s.placement == "summary"]
    context = _context(result)
    parts += [_design_section(d, dpi, context) for d in result.designs + result.references]
    try:
        parts.append(_loop_section(result, dpi))
    except ModelError as exc:
        log.warning("report: loop functions skipped: %s", exc)
        parts.append(note(f"Loop functions skipped: {exc}"))
    parts.append(_sweeps_section(result))
    parts += [s.html for s in extra if s.placement != "summary"]
    body = "\n".join(s for s in parts if s)
    run_id = result.attrs.get("run_id")
    run_meta = f'<meta name="maglev-run-id" content="{esc(str(run_id))}">\n' if run_id else ""
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n{run_meta}'
            f"<title>maglev report: {title}</title>\n<style>{CSS}</style>\n</head>\n"
            f"<body>\n{body}\n</body>\n</html>\n")


def build_report(h5_path, out_html_path, *, dpi: int = 200, sections: Sequence[SectionSource] = ()) -> Path:
    """Write the self-contained HTML report of a result file.

    Parameters
    ----------
    h5_path : str or pathlib.Path
        Result file written by the pipeline; the only input.
    out_html_path : str or pathlib.Path
        Where to write the report; parent directories are created. The file
        is written to a temporary file in the same directory, then renamed,
        so a reader never sees a half-written report.
    dpi : int
        Resolution of the embedded PNG figures.
    sections : sequence of callables
        Extra sections, as for :func:`render_report`.

    Returns
    -------
    pathlib.Path
        ``out_html_path``.

    Raises
    ------
    SpecError
        If ``h5_path`` does not exist or is not an HDF5 file.
    """
    out = Path(out_html_path)
    if out.is_symlink():
        out = out.resolve()  # the pair's link (artifacts/outdir.py): rewrite the file it points to
    text = render_report(h5_path, dpi=dpi, sections=sections)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        os.chmod(tmp, umask_mode())  # mkstemp creates 0600; the report follows the umask like the result file
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out
