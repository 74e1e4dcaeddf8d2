"""Report section of the disturbance-rejection study (AMB spindle paper, Figs. 5-9).

Draws the ``designs/<design>/disturbance`` groups written by the pipeline
(:mod:`maglev_cli.studies.amb_disturbance`) and draws, for every design together:
the sensitivity (Fig. 5) and its zoom around omega0 with each design's band
(Fig. 6), the gap response to an unbalance of drifting frequency (Fig. 7),
``sigma_max(W_T T)`` (Fig. 8), and the closed-loop poles and the small-gain
test over the rotor-speed range (Fig. 9). One table collects the numbers.
"""

from __future__ import annotations

import numpy as np

from maglev_cli.report.figures import _new, render_png, thin
from maglev_cli.report.build import ReportSection
from maglev_cli.report.html_render import figure, table

STUDY = "disturbance"


def _studies(result) -> dict[str, dict]:
    """``{design: study dict with the design's attributes under "_attrs"}`` in the file's design order."""
    return {d.name: {**d.studies[STUDY], "_attrs": d.attrs} for d in result.designs if STUDY in d.studies}


def has_studies(result) -> bool:
    """Whether any design of the result has a disturbance study."""
    return bool(_studies(result))


def _label(name: str, st: dict) -> str:
    a = st["_attrs"]
    method = a.get("method", "")
    r = a.get("r")
    return f"{name} ({method}{'' if r is None or method == 'hinf_lmi' else f', r = {float(r):g}'})"


def _sensitivity_figures(studies: dict, dpi: int) -> tuple[str, str]:
    fig, axes = _new(width=7.2, height=3.6)
    ax = axes[0, 0]
    for i, (name, st) in enumerate(studies.items()):
        db = 20 * np.log10(np.maximum(st["sigma_S"], 1e-300))
        ax.semilogx(*thin(st["omega"], db), color=f"C{i}", linewidth=1.1, label=_label(name, st))
    ax.set_xlabel("omega [rad/s]")
    ax.set_ylabel("max singular value of S [dB]")
    ax.set_title("sensitivity (I + G K)^-1 (Fig. 5)", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    full = render_png(fig, dpi)
    fig, axes = _new(width=7.2, height=3.6)
    ax = axes[0, 0]
    w0 = None
    for i, (name, st) in enumerate(studies.items()):
        w0 = float(st["omega0"])
        db = 20 * np.log10(np.maximum(st["zoom_sigma_S"], 1e-300))
        ax.plot(st["zoom_omega"], db, color=f"C{i}", linewidth=1.1, label=_label(name, st))
        r = st["_attrs"].get("r")
        if r is not None and st["_attrs"].get("method") != "hinf_lmi":
            for edge in (1 - float(r), 1 + float(r)):
                ax.axvline(w0 * edge, color=f"C{i}", linestyle=":", linewidth=0.8)
    if w0 is not None:
        ax.axvline(w0, color="k", linewidth=0.6)
    ax.set_xlabel("omega [rad/s] (dotted: each design's band omega0 (1 +- r))")
    ax.set_ylabel("max singular value of S [dB]")
    ax.set_title("sensitivity around omega0 (Fig. 6)", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return full, render_png(fig, dpi)


def _drift_figure(studies: dict, dpi: int) -> str:
    n = len(studies)
    fig, axes = _new(width=7.2, height=1.5 + 1.3 * n, rows=n, sharex=True)
    for i, (name, st) in enumerate(studies.items()):
        ax = axes[i, 0]
        y = st["drift_y"]
        y = y[0] if y.ndim == 2 else y
        ax.plot(*thin(st["drift_t"], 1e6 * y, n=4000), color=f"C{i}", linewidth=0.6)
        ax.set_ylabel("g_r1 [um]", fontsize=8)
        ax.set_title(_label(name, st), fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("t [s]")
    return render_png(fig, dpi)


def _wt_figure(studies: dict, dpi: int) -> str | None:
    if not any("wt_T" in st for st in studies.values()):
        return None
    fig, axes = _new(width=7.2, height=3.4)
    ax = axes[0, 0]
    for i, (name, st) in enumerate(studies.items()):
        if "wt_T" in st:
            ax.loglog(*thin(st["omega"], st["wt_T"]), color=f"C{i}", linewidth=1.1, label=_label(name, st))
    ax.axhline(1.0, color="k", linewidth=0.8)
    ax.set_xlabel("omega [rad/s]")
    ax.set_ylabel("max singular value of W_T T")
    ax.set_title("robust stability against (I + Delta_T W_T) G_0 (Fig. 8): below 1 is robust", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    return render_png(fig, dpi)


def _speed_figure(studies: dict, dpi: int) -> str:
    fig, axes = _new(width=7.2, height=6.4, rows=2)
    for i, (name, st) in enumerate(studies.items()):
        axes[0, 0].plot(st["speeds_rpm"], st["max_real_pole"], "o-", color=f"C{i}", markersize=2.5,
                        linewidth=1.0, label=_label(name, st))
        if "speed_small_gain" in st:
            axes[1, 0].loglog(*thin(st["speed_omega"], st["speed_small_gain"]), color=f"C{i}", linewidth=1.1)
            if "speed_mu_upper" in st:
                axes[1, 0].loglog(*thin(st["speed_omega"], st["speed_mu_upper"]), color=f"C{i}", linestyle="--",
                                  linewidth=0.9)
    axes[0, 0].axhline(0.0, color="k", linewidth=0.8)
    axes[0, 0].set_xlabel("rotor speed [rpm]")
    axes[0, 0].set_ylabel("max Re(closed-loop pole)")
    axes[0, 0].set_title("closed-loop stability over the speed range (controller fixed, Fig. 9)", fontsize=9)
    axes[0, 0].legend(fontsize=7)
    axes[1, 0].axhline(1.0, color="k", linewidth=0.8)
    axes[1, 0].set_xlabel("omega [rad/s]")
    axes[1, 0].set_ylabel("speed loop gain")
    axes[1, 0].set_title("speed deviation as uncertainty: small gain (solid), real mu upper bound (dashed)",
                         fontsize=9)
    for ax in axes[:, 0]:
        ax.grid(True, alpha=0.3)
    return render_png(fig, dpi)


def _table(studies: dict) -> str:
    headers = ["design", "method", "r", "zeta", "gamma", "gamma_opt", "norm at delta = 0", "worst norm, constant delta",
               "RP mu at gamma (upper / lower)", "re-check at check_zeta: zeta, worst norm, RP mu (upper / lower)",
               "max sigma(S) in band", "band share below nominal",
               "drift peak g_r1 [um]", "||W_T T||", "RS margin", "speed small gain", "speed mu",
               "stable 0-max rpm", "LMI solve [s]"]
    rows = []
    for name, st in studies.items():
        a = st["_attrs"]
        mu_u, mu_l = a.get("rp_mu_upper"), a.get("rp_mu_lower")
        # the design re-checked at another filter damping (the spindle: solved at 1e-5, re-checked at 1e-3)
        recheck = None if a.get("check_zeta") is None else (
            f"{float(a['check_zeta']):g}, {float(a['check_zeta_worst_grid_norm']):.5g}, "
            f"{float(a['check_zeta_rp_mu_upper']):.4g} / {float(a['check_zeta_rp_mu_lower']):.4g}")
        rows.append([
            name, a.get("method"), a.get("r"), a.get("zeta"), a.get("gamma"), a.get("gamma_optimal"),
            a.get("closed_loop_norm"), a.get("worst_grid_norm"),
            None if mu_u is None else f"{float(mu_u):.4g} / {float(mu_l):.4g}", recheck,
            st.get("band_sigma_S_max"), st.get("band_fraction_below_nominal"),
            None if "drift_peak" not in st else 1e6 * float(st["drift_peak"]),
            st.get("wt_T_peak"), st.get("rs_margin"), st.get("speed_small_gain_peak"), st.get("speed_mu_upper_peak"),
            st.get("stable_all_speeds"), a.get("lmi_solve_time_s"),
        ])
    return table(headers, rows, caption="Disturbance-rejection study: one row per design")


def disturbance_section(result, dpi: int = 100) -> str:
    """HTML of the study (``result``: :class:`~maglev_cli.artifacts.read.ResultData`), or "" when it has none."""
    studies = _studies(result)
    if not studies:
        return ""
    first = next(iter(studies.values()))
    parts = ['<h2 id="disturbance-study">Disturbance rejection and robustness (AMB study)</h2>',
             f"<p>Disturbance frequency omega0 = {float(first['omega0']):.6g} rad/s. gamma is the certified level "
             "(for robust_lmi: every time-varying delta in [-r, r]); the constant-delta grid and the "
             "robust-performance mu at gamma re-check it independently. The band share is the part of "
             "[omega0 (1 - r), omega0 (1 + r)] where the design's max singular value of S is below the nominal "
             "design's.</p>",
             _table(studies)]
    full, zoom = _sensitivity_figures(studies, dpi)
    parts.append(figure(full, "max singular value of the output sensitivity, every design", "sensitivity"))
    parts.append(figure(zoom, "zoom around omega0 with each robust design's band", "sensitivity zoom"))
    r = float(first.get("drift_r", 0.0))
    parts.append(figure(_drift_figure(studies, dpi),
                        f"gap g_r1 under an unbalance whose frequency drifts as omega0 (1 + {r:g} sin(2 pi t / T))",
                        "drift response"))
    wt = _wt_figure(studies, dpi)
    if wt:
        parts.append(figure(wt, "small-gain test against output-multiplicative uncertainty W_T", "W_T T"))
    parts.append(figure(_speed_figure(studies, dpi), "robust stability over the rotor-speed range", "speed"))
    return "\n".join(parts)



def report_section(result, dpi: int = 100) -> ReportSection | None:
    """The study as a report section at the end (None when the file holds no study)."""
    html = disturbance_section(result, dpi)
    return ReportSection(html, "disturbance-study", "disturbance study") if html else None
