"""Report figures as base64-encoded PNG strings (rendered at twice the displayed size: crisp when zoomed).

Figures are drawn on ``matplotlib.figure.Figure`` with the Agg canvas
directly, not through ``pyplot``: no global backend switch, no figure
registry to leak, and the report can be built from any thread or process.
Each function returns the PNG as base64 text, ready for a ``data:`` URI, or
None when the record holds nothing to draw.
"""

from __future__ import annotations

import base64
import io

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

LEVEL_COLORS = {"full": "C0", "reduced": "C1", "discrete": "C2"}
LOOP_LABELS = {"S": "|S|", "SG": "|S G|", "KS": "|K S|", "T": "|T|"}
_CURVE_STYLE = {  # verification curve -> (line style, legend suffix)
    "mu_upper": ("-", "mu upper"),
    "mu_lower": ("--", "mu lower"),
    "sigma_max": (":", "sigma_max"),
    "rs_upper": ("-.", "robust stability (mu upper)"),
    "rs_lower": ((0, (3, 1, 1, 1, 1, 1)), "robust stability (mu lower)"),
    "np_sigma": ((0, (1, 3)), "nominal performance (sigma_max)"),
}


MAX_POINTS = 800  # per drawn line: more than a figure's pixel width, far fewer than the stored grids


def thin(x: np.ndarray, *ys: np.ndarray, n: int = MAX_POINTS):
    """At most about ``n`` points of a curve for drawing, keeping each bin's extremes (peaks stay visible).

    Agg rendering cost grows with the points drawn; the stored data keep every point.
    """
    x = np.asarray(x)
    if x.size <= n:
        return (x, *ys)
    bins = max(n // 2, 1)
    width = -(-x.size // bins)  # ceil
    keep = [np.array([0, x.size - 1])]
    for y in ys:
        y = np.asarray(y, dtype=float)
        padded = np.full(bins * width, np.nan)
        padded[: y.size] = y
        blocks = padded.reshape(bins, width)
        finite = np.isfinite(blocks)
        rows = np.nonzero(finite.any(axis=1))[0]
        hi = np.where(finite, blocks, -np.inf)[rows].argmax(axis=1)
        lo = np.where(finite, blocks, np.inf)[rows].argmin(axis=1)
        keep += [rows * width + hi, rows * width + lo]
    idx = np.unique(np.concatenate(keep))
    idx = idx[idx < x.size]
    return (x[idx], *(np.asarray(y)[idx] for y in ys))


def render_png(fig: Figure, dpi: int) -> str:
    """Render a figure to base64 PNG text."""
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    # Software=None drops the version stamp so equal data give equal bytes.
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _new(width=6.4, height=3.4, rows=1, cols=1, sharex=False):
    """Figure and axes grid with fixed margins in inches.

    Fixed margins instead of constrained layout or ``bbox_inches="tight"``:
    those measure every tick label of the log axes and made a 2 x 2 figure
    take about 1 s to render instead of 0.2 s.
    """
    fig = Figure(figsize=(width, height))
    axes = fig.subplots(rows, cols, sharex=sharex, squeeze=False)
    # Margins: 0.8 in left (tick labels + y label), 0.55 in bottom, 0.35 in top
    # (title), 0.15 in right; 0.6 in between rows (title) and 0.8 in between columns.
    fig.subplots_adjust(left=0.8 / width, right=1 - 0.15 / width, bottom=0.55 / height,
                        top=1 - 0.35 / height, hspace=0.6 * rows / (height - 0.9),
                        wspace=0.8 * cols / (width - 0.95))
    return fig, axes


def _positive(omega, *arrays):
    """Mask of finite samples at positive frequency (for log axes)."""
    mask = np.isfinite(omega) & (omega > 0)
    for arr in arrays:
        mask &= np.isfinite(arr)
    return mask


LOWER_STYLE = dict(linestyle=(0, (3, 2)), linewidth=1.1)  # lower bounds: dashed, in a darker shade of the colour


def _darker(color, factor: float = 0.55):
    """A darker shade of a matplotlib colour (the lower bound's, so it shows where it lies on the upper)."""
    from matplotlib.colors import to_rgb
    return tuple(factor * c for c in to_rgb(color))
_MU_PANELS = (  # (upper curve, lower curve, panel title)
    ("mu_upper", "mu_lower", "robust performance: mu of the whole structure"),
    ("rs_upper", "rs_lower", "robust stability: mu of the uncertainty blocks"),
    ("np_sigma", None, "nominal performance: sigma_max of the performance channel"),
    ("sigma_max", None, "sigma_max of the whole closed loop (unscaled)"),
)


def _suptitle(fig, title: str) -> None:
    """A figure title above the panel titles (0.35 in more room at the top)."""
    height = fig.get_figheight()
    fig.subplots_adjust(top=fig.subplotpars.top - 0.35 / height)
    fig.suptitle(title, fontsize=10, y=1 - 0.08 / height, va="top")


def _loglog(ax, x, y, **kw):
    mask = _positive(x, y) & (np.asarray(y) > 0)
    if mask.any():
        ax.loglog(*thin(x[mask], y[mask]), **kw)
        return True
    return False


def _unit_line(ax):
    ax.axhline(1.0, color="0.45", linewidth=0.8, linestyle=":", zorder=0)


def mu_verification_figure(verification: dict, title: str, dpi: int) -> str | None:
    """Mu bounds on their own log axes: robust performance, robust stability, nominal performance, sigma_max.

    One panel per quantity (only those stored); colour is the controller level, the upper bound solid and
    the lower bound dashed; a dotted line marks 1.
    """
    present = [(u, lo, t) for u, lo, t in _MU_PANELS
               if any(ver.omega is not None and u in ver.curves for ver in verification.values())]
    if not present:
        return None
    cols = 2 if len(present) > 1 else 1
    rows = -(-len(present) // cols)
    fig, axes = _new(width=9.0 if cols == 2 else 6.4, height=2.9 * rows + 0.5, rows=rows, cols=cols)
    drawn = False
    for ax, (up, lo, panel) in zip(axes.ravel(), present):
        for level, ver in verification.items():
            if ver.omega is None:
                continue
            color = LEVEL_COLORS.get(level, "C3")
            if up in ver.curves:
                drawn |= _loglog(ax, ver.omega, ver.curves[up], color=color, linewidth=1.4, label=f"{level} upper")
            if lo is not None and lo in ver.curves:
                _loglog(ax, ver.omega, ver.curves[lo], color=_darker(color), label=f"{level} lower", **LOWER_STYLE)
        if up != "sigma_max":
            _unit_line(ax)
            tops = [np.nanmax(v.curves[up]) for v in verification.values() if up in v.curves and v.curves[up].size]
            top = max([t for t in tops if np.isfinite(t) and t > 0] or [1.0])
            lo_now, hi_now = ax.get_ylim()
            # Three decades below the largest upper bound: a weak (real-block) lower bound far below stays
            # clipped at the axis instead of squeezing the curves that matter.
            ax.set_ylim(max(lo_now, 1e-3 * min(top, 1.0)), max(hi_now, 1.3))
        ax.set_title(panel, fontsize=9)
        ax.set_ylabel("mu" if up.startswith(("mu", "rs")) else "sigma_max")
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=7, loc="best", framealpha=0.8)
    for ax in axes.ravel()[len(present):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("omega [rad/s]")
    if not drawn:
        return None
    _suptitle(fig, title)
    return render_png(fig, dpi)


def iterations_figure(iterations: list, title: str, dpi: int) -> str | None:
    """Mu upper bound (solid) and lower bound (dashed) of every D-K iteration, log axes."""
    usable = [it for it in iterations if it.omega is not None and it.mu_upper is not None
              and it.mu_upper.shape == it.omega.shape]
    if not usable:
        return None
    fig, axes = _new(width=7.2, height=3.8)
    ax = axes[0, 0]
    colors = _sequential_colors(len(usable))
    for it, color in zip(usable, colors):
        _loglog(ax, it.omega, it.mu_upper, color=color, linewidth=1.4, label=f"k = {it.k} upper")
        if it.mu_lower is not None and it.mu_lower.shape == it.omega.shape:
            _loglog(ax, it.omega, it.mu_lower, color=_darker(color), label=f"k = {it.k} lower", **LOWER_STYLE)
    _unit_line(ax)
    ax.set_xlabel("omega [rad/s]")
    ax.set_ylabel("mu")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="best", framealpha=0.8)
    return render_png(fig, dpi)


def dscales_figure(iterations: list, block_names, title: str, dpi: int) -> str | None:
    """D scalings of each D-K iteration: the frequency-wise data (dots) and the fitted |D_j(j omega)| (line).

    One panel per scaled block (the last block's scaling is 1 and not drawn); colour is the iteration.
    """
    usable = [it for it in iterations if getattr(it, "dscales", None) is not None]
    if not usable:
        return None
    n_blocks = usable[0].dscales.data.shape[0]
    shown = max(n_blocks - 1, 1)
    cols = min(shown, 2)
    rows = -(-shown // cols)
    fig, axes = _new(width=4.6 * cols + 0.4, height=2.8 * rows + 0.4, rows=rows, cols=cols)
    colors = _sequential_colors(len(usable))
    for j, ax in enumerate(axes.ravel()[:shown]):
        for it, color in zip(usable, colors):
            d = it.dscales
            if j >= d.data.shape[0]:
                continue
            mask = _positive(d.omega, d.data[j]) & (d.data[j] > 0)
            x, y = thin(d.omega[mask], d.data[j][mask], n=300)
            ax.loglog(x, y, linestyle="none", marker=".", markersize=2.5, color=color, alpha=0.6)
            order = d.orders[j] if j < len(d.orders) else "?"
            _loglog(ax, d.omega, d.fit[j], color=color, linewidth=1.4, label=f"k = {it.k}: fit, order {order}")
        name = block_names[j] if j < len(block_names) else f"block {j + 1}"
        ax.set_title(f"d for {name} (dots: data, line: fit)", fontsize=9)
        ax.set_ylabel("|d|")
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=7, loc="best", framealpha=0.8)
    for ax in axes.ravel()[shown:]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("omega [rad/s]")
    _suptitle(fig, title)
    return render_png(fig, dpi)


def gscales_figure(iterations: list, block_names, title: str, dpi: int) -> str | None:
    """G scalings of each D-G-K step: the g realized by the fitted ``[p; q]`` systems, one panel per real block.

    Parameters
    ----------
    iterations : list
        Iteration records with ``dscales`` (those with ``dscales.g_fit`` are drawn).
    block_names : sequence of str
        Block names in block order.
    title : str
        Figure title.
    dpi : int
        Resolution.

    Returns
    -------
    str or None
        The PNG (base64), or None without any D-G-K step.
    """
    usable = [it for it in iterations if getattr(it, "dscales", None) is not None
              and getattr(it.dscales, "g_fit", None) is not None]
    if not usable:
        return None
    # iterations have their own grids (refined around their peaks): per iteration, then combined
    n_blocks = max(it.dscales.g_fit.shape[0] for it in usable)
    g_any = np.zeros(n_blocks, dtype=bool)
    for it in usable:
        g_any[: it.dscales.g_fit.shape[0]] |= np.any(np.abs(it.dscales.g_fit) > 0, axis=1)
    blocks = [j for j in range(n_blocks) if g_any[j]]
    if not blocks:
        return None
    cols = min(len(blocks), 2)
    rows = -(-len(blocks) // cols)
    fig, axes = _new(width=4.6 * cols + 0.4, height=2.8 * rows + 0.4, rows=rows, cols=cols)
    colors = _sequential_colors(len(usable))
    for j, ax in zip(blocks, axes.ravel()):
        for it, color in zip(usable, colors):
            g = it.dscales.g_fit
            if j >= g.shape[0]:
                continue
            order = it.dscales.g_orders[j] if j < len(it.dscales.g_orders) else "?"
            x, y = thin(it.dscales.omega, g[j], n=400)
            ax.semilogx(x, y, color=color, linewidth=1.4, label=f"k = {it.k}: [p; q] order {order}")
        name = block_names[j] if j < len(block_names) else f"block {j + 1}"
        ax.set_title(f"g for {name} (realized by the fit)", fontsize=9)
        ax.set_ylabel("g")
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=7, loc="best", framealpha=0.8)
    for ax in axes.ravel()[len(blocks):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("omega [rad/s]")
    _suptitle(fig, title)
    return render_png(fig, dpi)


def _sequential_colors(n):
    from matplotlib import colormaps
    cmap = colormaps["viridis"]
    return [cmap(x) for x in np.linspace(0.0, 0.85, max(n, 1))]


def loop_functions_figure(omega: np.ndarray, magnitudes: dict, dpi: int) -> str | None:
    """|S|, |S G|, |K S|, |T| in dB for every controller, 2 x 2 panels.

    ``magnitudes`` maps a controller label to ``{"S": sigma_max array, ...}``.
    """
    if not magnitudes:
        return None
    fig, axes = _new(width=9.0, height=6.4, rows=2, cols=2, sharex=True)
    for ax, key in zip(axes.ravel(), LOOP_LABELS):
        for i, (label, mags) in enumerate(magnitudes.items()):
            mag = mags[key]
            with np.errstate(divide="ignore"):
                db = 20.0 * np.log10(mag)  # magnitude in dB: 20 log10 sigma_max
            mask = _positive(omega, db)
            ax.semilogx(*thin(omega[mask], db[mask]), color=f"C{i % 10}", linewidth=1.2, label=label)
        ax.set_title(f"max singular value of {LOOP_LABELS[key][1:-1]}", fontsize=9)
        ax.set_ylabel("dB")
        ax.grid(True, which="major", alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("omega [rad/s]")
    axes[0, 0].legend(fontsize=7, framealpha=0.8)
    return render_png(fig, dpi)


def controller_bode_figure(omega: np.ndarray, responses: dict, title: str, dpi: int) -> str | None:
    """Controller magnitude (dB) and phase (deg) per level, overlaid.

    ``responses`` maps a level to ``(omega_level, H)`` with ``H`` complex ``(out, in, F)``. A SISO controller
    shows ``|K|`` and its phase; a MIMO one its largest and smallest singular values and the phase of its
    (1, 1) entry.
    """
    if not responses:
        return None
    fig, axes = _new(width=7.6, height=5.2, rows=2, sharex=True)
    mag_ax, ph_ax = axes[0, 0], axes[1, 0]
    styles = {"full": "-", "reduced": "--", "discrete": ":"}
    mimo = False
    for level, (w, H) in responses.items():
        color = LEVEL_COLORS.get(level, "C3")
        stack = np.moveaxis(H, -1, 0)
        sv = np.linalg.svd(stack, compute_uv=False)
        mimo |= min(H.shape[:2]) > 1
        with np.errstate(divide="ignore"):
            top = 20 * np.log10(sv[:, 0])
            low = 20 * np.log10(sv[:, -1])
        m = _positive(w, top)
        mag_ax.semilogx(*thin(w[m], top[m]), color=color, linestyle=styles.get(level, "-"), linewidth=1.4,
                        label=f"{level}" + (" (max sv)" if min(H.shape[:2]) > 1 else ""))
        # The smallest singular value only where it is not numerically zero (a wide controller, 6 x 10 for the
        # stage's [r; y], is rank deficient by construction: its min sv is rounding noise).
        low = np.where(sv[:, -1] > 1e-8 * sv[:, 0], low, np.nan)
        if min(H.shape[:2]) > 1 and np.isfinite(low).mean() > 0.5:
            m2 = _positive(w, low)
            mag_ax.semilogx(*thin(w[m2], low[m2]), color=color, linestyle=styles.get(level, "-"), linewidth=0.8,
                            alpha=0.6, label=f"{level} (min sv)")
        phase = np.degrees(np.unwrap(np.angle(H[0, 0, :])))
        m3 = _positive(w, phase)
        ph_ax.semilogx(*thin(w[m3], phase[m3]), color=color, linestyle=styles.get(level, "-"), linewidth=1.3,
                       label=level)
    mag_ax.set_ylabel("magnitude [dB]")
    mag_ax.set_title(title, fontsize=10)
    ph_ax.set_ylabel("phase of K(1,1) [deg]" if mimo else "phase [deg]")
    ph_ax.set_xlabel("omega [rad/s]")
    for ax in (mag_ax, ph_ax):
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=7, framealpha=0.8)
    return render_png(fig, dpi)


def _axis_label(kind: str, names, units) -> str:
    unit_set = sorted({u for u in units if u})
    text = kind if not names or len(names) > 3 else ", ".join(names)
    return f"{text} [{', '.join(unit_set)}]" if unit_set else text


def time_response_figure(simulations: list, title: str, dpi: int, output_names=(), input_names=(),
                         output_units=(), input_units=()) -> str | None:
    """Outputs y (top) and inputs u (bottom) of one simulated case, the controller levels overlaid.

    Colour is the channel (one per output or input; for a single channel, the controller level), line style
    the controller level (full solid, reduced dashed, discrete dotted); axis labels carry the units where the
    plant declares them.
    """
    if not simulations:
        return None
    has_u = any(sim.u is not None for sim in simulations)
    n_y = max(sim.y.shape[1] for sim in simulations)
    fig, axes = _new(width=7.6, height=5.4 if has_u else 3.2, rows=2 if has_u else 1, sharex=True)
    fig.subplots_adjust(left=1.0 / 7.6, right=1 - 1.9 / 7.6)
    styles = {"full": "-", "reduced": "--", "discrete": ":"}
    order = {"full": 0, "reduced": 1, "discrete": 2}
    single = n_y == 1 and all(sim.u is None or sim.u.shape[1] == 1 for sim in simulations)
    for sim in sorted(simulations, key=lambda s_: order.get(s_.case.split("_", 1)[0], 3)):
        level = sim.case.split("_", 1)[0]
        style = styles.get(level, "-.")

        def color(j):  # one channel: colour is the level; several: colour is the channel, style the level
            return LEVEL_COLORS.get(level, "C3") if single else f"C{j % 10}"

        for j in range(sim.y.shape[1]):
            name = output_names[j] if j < len(output_names) else f"y{j + 1}"
            axes[0, 0].plot(*thin(sim.t, sim.y[:, j]), color=color(j), linewidth=1.3, linestyle=style,
                            label=f"{name} ({level})")
        if has_u and sim.u is not None:
            for j in range(sim.u.shape[1]):
                name = input_names[j] if j < len(input_names) else f"u{j + 1}"
                axes[1, 0].plot(*thin(sim.t, sim.u[:, j]), color=color(j), linewidth=1.2, linestyle=style,
                                label=f"{name} ({level})")
    axes[0, 0].set_ylabel(_axis_label("outputs y", output_names[:n_y], output_units))
    axes[0, 0].set_title(title, fontsize=10)
    axes[0, 0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), framealpha=0.8)
    if has_u:
        axes[1, 0].set_ylabel(_axis_label("inputs u", input_names, input_units))
        axes[1, 0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), framealpha=0.8)
    axes[-1, 0].set_xlabel("t [s]")
    for ax in axes.ravel():
        ax.grid(True, alpha=0.3)
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 4))
    return render_png(fig, dpi)


def hsv_figure(hsv: np.ndarray, order, title: str, dpi: int) -> str | None:
    """Hankel singular values on a log axis, with the kept order marked."""
    hsv = np.asarray(hsv, dtype=float)
    index = np.arange(1, hsv.size + 1)
    mask = np.isfinite(hsv) & (hsv > 0)
    if not mask.any():
        return None
    fig, axes = _new(height=2.8)
    ax = axes[0, 0]
    ax.semilogy(index[mask], hsv[mask], "o-", color="C0", markersize=4)
    if isinstance(order, (int, float)) and 0 < order < hsv.size:
        ax.axvline(order + 0.5, color="C3", linestyle="--", linewidth=1.0, label=f"kept order {int(order)}")
        ax.legend(fontsize=7)
    ax.set_xlabel("index i")
    ax.set_ylabel("sigma_i")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="major", alpha=0.3)
    return render_png(fig, dpi)
