"""``maglev export``: a stored controller to C99 code (after the word-length check), MAT or JSON.

Reads the result file through :mod:`maglev_cli.artifacts.read`, rebuilds the
plant and the generalized plant from the stored spec text (the word-length
check closes the loop with them), picks or checks a realization
(:mod:`maglev_cli.post.realizations`, :mod:`maglev_cli.verification.wordlength`)
and writes the files with :mod:`maglev_cli.artifacts.export_c`,
``export_mat`` or ``export_json``. Nothing is written when the check refuses.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import control as ct
import numpy as np

from maglev_cli import __version__ as MAGLEV_VERSION
from maglev_cli import artifacts
from maglev_cli.artifacts.export_c import CExportInfo, c_identifier, write_c
from maglev_cli.artifacts.export_json import write_json
from maglev_cli.artifacts.export_mat import write_mat
from maglev_cli.errors import AnalysisError, ModelError, SpecError
from maglev_cli.model.build import build_generalized_plant, build_plant
from maglev_cli.pipeline.design import controller_signal_names, grid_settings
from maglev_cli.pipeline.methods import METHODS
from maglev_cli.post.discretize import STABILITY_MARGIN
from maglev_cli.post.fixedpoint import FIXED_PRECISIONS
from maglev_cli.post.realizations import REALIZATIONS, available_realizations, realize
from maglev_cli.progress import Progress, quiet
from maglev_cli.spec import parse_spec
from maglev_cli.systems import abcd, sample_time
from maglev_cli.verification.wordlength import (ALL_PRECISIONS, LoopModel, WordLengthResult, check_wordlength,
                                                implementation, reference_mu, screen_wordlength)

FORMATS = ("c", "mat", "json")
LEVELS = ("discrete", "reduced", "full")
TWO_DOF_METHODS = ("loop_shaping_2dof",)
MIN_STEPS, MAX_STEPS = 500, 20000


@dataclass(frozen=True)
class ExportResult:
    """What ``maglev export`` did.

    Attributes
    ----------
    files : list of pathlib.Path
        The files written.
    design, level, realization, precision : str
        The exported controller and how.
    candidates : list of WordLengthResult
        C only: every realization screened at the precision (stability, response, step; no mu).
    check : WordLengthResult or None
        C only: the full check of the exported realization.
    """

    files: list
    design: str
    level: str
    realization: str
    precision: str
    candidates: list = field(default_factory=list)
    check: WordLengthResult | None = None


@dataclass(frozen=True)
class _Controller:
    spec_name: str
    design: str
    level: str
    K: ct.StateSpace
    input_names: tuple
    output_names: tuple
    two_dof: bool
    plant: ct.StateSpace
    plant_input_names: tuple
    plant_output_names: tuple
    loop: LoopModel
    verification: dict


def _pick_design(result, design: str | None, level: str):
    with_level = [d for d in result.designs if level in d.controllers]
    if design is not None:
        d = result.design(design) if design in [x.name for x in result.designs] else None
        if d is None:
            raise SpecError("--design", f"{result.path} has no design {design!r}; it has "
                                        f"{', '.join(x.name for x in result.designs) or 'none'}")
        if level not in d.controllers:
            raise SpecError("--level", f"design {design!r} has no {level} controller (it has "
                                       f"{', '.join(d.controllers) or 'none'}); add discretize to the design in the spec "
                                       "for a discrete one")
        return d
    if len(with_level) == 1:
        return with_level[0]
    if not with_level:
        raise SpecError("--level", f"no design in {result.path} has a {level} controller")
    raise SpecError("--design", f"{result.path} has {level} controllers of {', '.join(d.name for d in with_level)}; "
                                "choose one with --design")


def _steps(spec, dt: float) -> int:
    t_final = spec.simulation.t_final if spec.simulation is not None else None
    n = int(round(t_final / dt)) if t_final else 2000
    return int(min(max(n, MIN_STEPS), MAX_STEPS))


def _load(h5_path: Path, design: str | None, level: str) -> _Controller:
    result = artifacts.read_result(h5_path, require=True)
    d = _pick_design(result, design, level)
    stored = d.controllers[level]
    K = stored.to_state_space()
    try:
        spec = parse_spec(result.spec_yaml, str(h5_path))
    except SpecError as exc:
        raise SpecError("", f"{h5_path}: its stored spec no longer validates ({exc}); re-run maglev design") from None
    plant = build_plant(spec)
    settings = spec.designs.get(d.name)
    if settings is None:
        raise SpecError("--design", f"{h5_path}: the stored spec has no design {d.name!r}")
    two_dof = settings.method in TWO_DOF_METHODS
    gp = None
    if spec.interconnection is not None and METHODS[settings.method].uses_interconnection:
        overrides = d.name if settings.systems or getattr(settings, "r", None) is not None else None
        gp = build_generalized_plant(spec, plant, overrides)
    default_in, default_out = controller_signal_names(gp, plant, two_dof)
    names_in = stored.input_names or default_in
    names_out = stored.output_names or default_out
    if len(names_in) != K.ninputs or len(names_out) != K.noutputs:
        raise ModelError(f"{h5_path}: {len(names_in)} input / {len(names_out)} output names for a "
                         f"{K.noutputs}x{K.ninputs} controller")
    dt = sample_time(K)
    sim = spec.simulation
    loop = LoopModel(
        plant=plant.system, gp=gp, grid=grid_settings(spec.analysis), two_dof=two_dof,
        steps=_steps(spec, dt) if dt else 0,
        input_disturbance=None if sim is None or sim.input_disturbance is None else np.asarray(sim.input_disturbance),
        reference=None if sim is None or sim.reference is None else np.asarray(sim.reference),
    )
    v = d.verification.get(level)
    return _Controller(result.attrs.get("spec_name", spec.name), d.name, level, K, tuple(names_in), tuple(names_out),
                       two_dof, plant.system, tuple(plant.input_names), tuple(plant.output_names), loop,
                       dict(v.attrs) if v is not None else {})


def _convention(two_dof: bool) -> str:
    return "u = K [r; y] (reference, then measurement)" if two_dof else "u = K e, e = r - y (negative feedback)"


def _alternatives(K: ct.StateSpace, loop: LoopModel, exclude: tuple[str, str]) -> list[WordLengthResult]:
    out = []
    for prec in ALL_PRECISIONS:
        for kind in _kinds(K, prec):
            if (kind, prec) == exclude:
                continue
            out.append(screen_wordlength(K, kind, prec, loop))
    return out


def _kinds(K: ct.StateSpace, precision: str) -> tuple[str, ...]:
    """The realizations offered at a precision (fixed point: no sections)."""
    return tuple(k for k in available_realizations(K) if precision not in FIXED_PRECISIONS or k != "sos")


def _describe(w: WordLengthResult) -> str:
    return f"{w.precision} {w.realization} (max |z| {w.max_abs_pole:.7f}, {w.operations['multiplies']} multiplies)"


def choose_realization(K: ct.StateSpace, loop: LoopModel, precision: str, realization: str | None = None,
                       progress: Progress = quiet) -> tuple[WordLengthResult, list[WordLengthResult]]:
    """Screen every realization at ``precision``, then fully check the requested one or the cheapest that passes.

    Parameters
    ----------
    K : control.StateSpace
        The discrete controller.
    loop : LoopModel
        What the check closes it with.
    precision : str
        ``float32`` or ``float64``.
    realization : str, optional
        The realization to check; None: the one with the fewest multiplies that passes.
    progress : callable
        Receives one line per realization (operations, memory, pole radius, step error, safe bits).

    Returns
    -------
    check : WordLengthResult
        The full check (with mu) of the chosen realization.
    candidates : list of WordLengthResult
        The screen of every realization at ``precision``.

    Raises
    ------
    SpecError
        The realization does not exist for this controller.
    AnalysisError
        The requested realization (or every one) fails; the message lists the realizations and precisions that
        would work.
    """
    kinds = _kinds(K, precision)
    if realization is not None and realization not in kinds:
        raise SpecError("--realization", f"{realization!r} is not available for this {K.noutputs}x{K.ninputs} "
                                         f"controller; choose one of {', '.join(kinds)}")
    candidates = [screen_wordlength(K, kind, precision, loop) for kind in kinds]
    for w in candidates:
        progress(f"  {w.realization:6s} {precision}: {w.operations['multiplies']:4d} mult, "
                 f"{w.operations['additions']:4d} add, {w.memory['coefficients']:5d} B coefficients, "
                 f"{w.memory['states']:4d} B states; max |z| {w.max_abs_pole:.7f} (float64 "
                 f"{w.reference_max_abs_pole:.7f}), step error {w.step_error:.2e}, smallest safe "
                 f"{w.smallest_safe_bits if w.smallest_safe_bits is not None else '-'} bits"
                 f"{f', {w.accumulators} mode(s) on |z| = 1 after rounding (pure accumulators)' if w.accumulators else ''}"
                 f"{'' if w.ok else ': ' + '; '.join(w.problems)}")
    if candidates and not any(w.reference_max_abs_pole < 1.0 - STABILITY_MARGIN for w in candidates):
        radius = candidates[0].reference_max_abs_pole
        raise AnalysisError(
            f"the discrete controller's sampled-data loop is not stable by the margin {STABILITY_MARGIN:g} even in "
            f"float64 (max |z| = 1 - {1.0 - radius:.3g}): no word length can fix that. A closed-loop pole that slow "
            "(often a weight's near-integrator) needs a longer sample time, or a faster pole in the design; "
            "for a loop-shaping design whose weight acts on an input direction the plant cannot see (the stage's "
            "twist), reduce the implemented controller (reduce: {part: implemented}), which drops that mode"
        )
    mu_ref = reference_mu(K, loop)
    order = [realization] if realization is not None else \
        [w.realization for w in sorted(candidates, key=lambda w: w.operations["multiplies"]) if w.ok]
    tried = []
    for kind in order:
        w = check_wordlength(K, kind, precision, loop, mu_ref)
        if w.ok:
            return w, candidates
        tried.append(w)
    failed = tried[0] if tried else next((w for w in candidates if w.realization == realization), None)
    why = "; ".join(failed.problems) if failed is not None else "no realization passes the quick screen"
    what = f"{precision} {realization}" if realization else f"every {precision} realization"
    alternatives = [w for w in _alternatives(K, loop, (realization or "", precision))
                    if w.ok and not (realization is None and w.precision == precision)]
    hint = ("would work (stable, step response kept; mu is checked when you export it): "
            + ", ".join(_describe(w) for w in alternatives)) if alternatives else "no realization or precision works"
    raise AnalysisError(f"{what} fails the word-length check ({why}); {hint}. Choose it with --realization/--precision")


def _notes(c: _Controller, h5_path: Path, w: WordLengthResult) -> dict:
    notes = {"source": f"{h5_path} (maglev {MAGLEV_VERSION})"}
    radius = f"{w.max_abs_pole:.9f} (float64 controller {w.reference_max_abs_pole:.9f})"
    notes["loop max |z|"] = radius
    if w.mu_peak is not None:
        notes["mu peak"] = (f"{w.mu_peak:.6g} (float64 {w.reference_mu_peak:.6g}, change "
                            f"{100 * w.mu_change:+.4f} %), unit circle below Nyquist")
    else:
        notes["mu peak"] = "not defined (no uncertainty structure: loop-shaping design)"
    notes["step error"] = f"{w.step_error:.3e} of the peak (closed loop, {c.loop.steps} samples)"
    notes["safe from"] = (f"{w.smallest_safe_bits} significant bits ({w.smallest_safe_precision})"
                          if w.smallest_safe_bits is not None else "no word length (53 bits are not enough)")
    return notes


def _plain_system(K: ct.StateSpace, names_in, names_out, A=None, B=None, C=None, D=None) -> dict:
    a, b, c, d = abcd(K) if A is None else (A, B, C, D)
    return {"A": a, "B": b, "C": c, "D": d, "dt": sample_time(K), "input_names": list(names_in),
            "output_names": list(names_out)}


def export_result(h5_path: str | Path, design: str | None = None, level: str = "discrete", fmt: str = "c",
                  precision: str | None = None, realization: str | None = None, out_dir: str | Path | None = None,
                  progress: Progress = quiet) -> ExportResult:
    """Export one stored controller.

    Parameters
    ----------
    h5_path : str or pathlib.Path
        A result file of ``maglev design``.
    design : str, optional
        The design (needed when several have the level).
    level : str
        ``discrete`` (default), ``reduced`` or ``full`` (MAT and JSON only for the continuous levels).
    fmt : str
        ``c``, ``mat`` or ``json``.
    precision : str, optional
        ``float32`` (default for C), ``float64``, or Q-format fixed point ``fixed16`` / ``fixed32`` (C only: binary
        points from the spec's closed-loop step with 4x headroom); MAT and JSON are float64.
    realization : str, optional
        ``dense``, ``modal`` or ``sos`` (C: default the cheapest that passes the check; MAT/JSON: ``dense``
        or ``modal``, default dense).
    out_dir : str or pathlib.Path, optional
        Output folder (default: ``export/`` beside the result file).
    progress : callable
        Progress channel.

    Returns
    -------
    ExportResult

    Raises
    ------
    SpecError
        Bad arguments (exit 2): unknown format, level, precision, realization or design.
    AnalysisError
        The word-length check refuses (exit 1); the message names what would work.
    """
    h5_path = Path(h5_path)
    if fmt not in FORMATS:
        raise SpecError("--format", f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")
    if level not in LEVELS:
        raise SpecError("--level", f"unknown level {level!r}; choose one of {', '.join(LEVELS)}")
    if precision is not None and precision not in ALL_PRECISIONS:
        raise SpecError("--precision", f"unknown precision {precision!r}; choose one of {', '.join(ALL_PRECISIONS)}")
    if realization is not None and realization not in REALIZATIONS:
        raise SpecError("--realization", f"unknown realization {realization!r}; choose one of {', '.join(REALIZATIONS)}")
    if fmt != "c" and precision not in (None, "float64"):
        raise SpecError("--precision", f"MAT and JSON files hold float64 matrices; {precision} is for C code")
    if precision in FIXED_PRECISIONS and realization == "sos":
        raise SpecError("--realization", "fixed point is generated for the dense and modal realizations")
    if fmt != "c" and realization == "sos":
        raise SpecError("--realization", "MAT and JSON files hold a state space (dense or modal), not sections")
    c = _load(h5_path, design, level)
    out = Path(out_dir) if out_dir is not None else h5_path.parent / "export"
    stem = c_identifier(c.spec_name, c.design, c.level)
    strings = {"spec_name": c.spec_name, "design": c.design, "level": c.level,
               "realization": realization or "dense", "convention": _convention(c.two_dof)}
    progress(f"[export] {c.design}/{c.level}: {c.K.nstates} states, {c.K.noutputs}x{c.K.ninputs}, "
             f"{'dt = %.6g us' % (sample_time(c.K) * 1e6) if sample_time(c.K) else 'continuous'}")
    if fmt == "c":
        if sample_time(c.K) is None:
            raise SpecError("--level", f"C code needs a discrete controller; {c.design}/{c.level} is continuous "
                                       "(export --level discrete, after discretize in the spec)")
        precision = precision or "float32"
        w, candidates = choose_realization(c.K, c.loop, precision, realization, progress)
        change = f", mu change {100 * w.mu_change:+.4f} %" if w.mu_change is not None else ", no mu (no structure)"
        progress(f"  chosen: {w.realization} {precision}: loop stable, max |z| {w.max_abs_pole:.7f}{change}, "
                 f"smallest safe precision {w.smallest_safe_precision or 'none'}")
        info = CExportInfo(stem, f"maglev controller {c.spec_name} / {c.design} / {c.level}", c.input_names,
                           c.output_names, _convention(c.two_dof), _notes(c, h5_path, w))
        files = write_c(out, info, implementation(c.K, w.realization, precision, c.loop)[1], precision)
        return ExportResult(files, c.design, c.level, w.realization, precision, candidates, w)
    kind = realization or "dense"
    if kind == "dense":
        K_sys = _plain_system(c.K, c.input_names, c.output_names)
    else:
        if sample_time(c.K) is None:
            raise SpecError("--realization", "the modal realization is built for discrete controllers")
        R = realize(c.K, kind)
        K_sys = _plain_system(c.K, c.input_names, c.output_names, R.A, R.B, R.C, R.D)
    plant = _plain_system(c.plant, c.plant_input_names, c.plant_output_names)
    info = {**c.verification, "order": int(c.K.nstates)}
    if fmt == "mat":
        files = [write_mat(out / f"{stem}.mat", K_sys, plant, strings, info)]
    else:
        files = [write_json(out / f"{stem}.json", K_sys, plant, strings, info)]
    return ExportResult(files, c.design, c.level, kind, "float64")
