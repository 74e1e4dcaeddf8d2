"""The worst-case part of a design's report section: robust stability margin and worst-case gain per level."""

from __future__ import annotations

import numpy as np

from maglev_cli.report.html_render import esc, table


def _pct(x: float):
    if x is None or x != x:
        return None
    return "inf" if np.isinf(x) else 100.0 * float(x)


def _num(x: float):
    if x is None or x != x:
        return None
    return "inf" if np.isinf(x) else float(x)


def _words(entries) -> str:
    return ", ".join(e.text for e in entries) if entries else "-"


def worst_case_html(design) -> str:
    """The worst-case table of a design (``designs/<d>/worst_case``); empty when none is stored.

    Parameters
    ----------
    design : maglev_cli.artifacts.read.DesignData
        A design read from the result file.

    Returns
    -------
    str
        HTML: one row per level for the margin, one for the worst-case gain, and the notes.
    """
    stored = getattr(design, "worst_case", None) or {}
    if not stored:
        return ""
    margin_rows, gain_rows, notes = [], [], []
    for level, w in stored.items():
        check = None
        if w.destabilizing_residual == w.destabilizing_residual:
            check = f"sigma_min(I - M Delta) {w.destabilizing_residual:.1e}"
            if w.destabilizing_pole_distance == w.destabilizing_pole_distance:
                check += f"; pole {w.destabilizing_pole_distance:.1e} from the axis point"
        margin_rows.append([level, _pct(w.margin_lower), _pct(w.margin_upper), _num(w.destabilizing_omega),
                            _words(w.destabilizing), check])
        if w.gain_upper == w.gain_upper or w.gain_lower == w.gain_lower:
            gain_rows.append([level, _num(w.nominal_gain), _num(w.gain_lower), _num(w.gain_upper),
                              _num(w.gain_omega), _words(w.worst)])
        notes += [f"{level}: {n}" for n in w.notes]
    parts = ["<h3>Worst case</h3>",
             table(["level", "tolerates [% of modelled] (guaranteed, 100/mu_RS upper)",
                    "destabilized at [%] (100/mu_RS lower)", "at [rad/s]", "destabilizing perturbation",
                    "check"], margin_rows,
                   caption="robust stability margin (as robstab): every perturbation up to the first percentage "
                           "of the modelled uncertainty keeps the loop stable; the perturbation shown, of the second "
                           "size, destabilizes it at the frequency given (checked: I - M Delta singular there, and "
                           "realized as a system it puts a closed-loop pole on the axis)")]
    if gain_rows:
        parts.append(table(["level", "nominal gain", "worst-case gain (lower)", "worst-case gain (upper)",
                            "worst at [rad/s]", "worst perturbation found"], gain_rows,
                           caption="worst-case peak gain of the weighted performance channel over the modelled "
                                   "uncertainty set (as wcgain): upper bound by a skewed-mu bisection on the grid, "
                                   "lower bound the recomputed peak gain of the loop with the perturbation shown; "
                                   "below 1: the performance requirement holds for every modelled plant"))
    if notes:
        parts.append("<ul>" + "".join(f"<li>{esc(n)}</li>" for n in notes) + "</ul>")
    return "".join(parts)
