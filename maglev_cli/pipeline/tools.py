"""Analyses of what the user already has: ``maglev mu`` (a constant matrix) and ``maglev reduce`` (a given system).

- :func:`matrix_mu`: upper and lower bound on mu of one complex matrix with any block
  structure (real and complex scalars, repeated, full blocks), the scalings and the
  destabilizing Delta, each checked here before it is reported: the lower bound by
  ``sigma_min(I - M Delta)`` and ``sigma_max(Delta) = 1 / lower``; a loose bound
  (gap above 0.1 %) gets the certified LMI bound of :mod:`maglev_cli.mu.lmi_bound` as
  a second opinion. The numerics are :mod:`maglev_cli.mu`'s, the same as the closed-loop analysis.
- :func:`reduce_given`: reduction of a system of a ``maglev reduce`` spec or of a
  reference controller of a design spec with :func:`maglev_cli.post.reduce.reduce_system`
  (the Hankel singular values, the a-priori bound and the achieved error; for a
  reference also the closed loop with the spec's plant and the mu of both controllers).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from maglev_cli.errors import AnalysisError, SpecError
from maglev_cli.model.build import build_generalized_plant, build_plant
from maglev_cli.model.lti import lti_system
from maglev_cli.mu.bounds import mu_bounds
from maglev_cli.mu.lmi_bound import lmi_mixed_upper
from maglev_cli.pipeline.design import grid_settings
from maglev_cli.post.reduce import METHODS as REDUCTION_METHODS
from maglev_cli.post.reduce import hankel_singular_values, reduce_system
from maglev_cli.spec.analysis import MatrixMuSpec, ReduceSystemSpec, parse_analysis_spec, parse_blocks
from maglev_cli.spec.load import parse_spec
from maglev_cli.systems import abcd
from maglev_cli.uncertainty import Block, BlockStructure
from maglev_cli.verification.robustness import verify_controller
from maglev_cli.spec.yaml_load import load_yaml

__all__ = ["MatrixMuResult", "ReduceGivenResult", "REDUCTION_ALIASES", "load_matrix", "matrix_mu", "mu_command",
           "reduce_command", "reduce_given"]

#: Short names of the reduction methods on the command line.
REDUCTION_ALIASES = {"balanced": "balanced_truncation", "truncate": "balanced_truncation",
                     "residualize": "balanced_residualization", "residualization": "balanced_residualization",
                     "hankel": "hankel_norm", **{m: m for m in REDUCTION_METHODS}}
# The LMI second opinion is one small SDP per bisection step: fine up to this size.
LMI_MAX_SIDE = 24
# Relative gap above which the LMI bound is tried.
LMI_GAP = 1e-3


@dataclass(frozen=True)
class MatrixMuResult:
    """mu bounds of one constant matrix and their certificates.

    Attributes
    ----------
    name : str
        The matrix's name (spec ``name`` or file stem).
    M : ndarray, complex, shape (n_z, n_w)
        The matrix (``z = M w``).
    structure : BlockStructure
        Blocks of Delta (``w = Delta z``).
    upper, lower : float
        Upper bound and certified lower bound.
    upper_source : str
        Which bound gave ``upper``: ``"D"`` (complex scalings), ``"D,G"`` (mixed) or ``"LMI"``.
    complex_upper : float or None
        With real blocks: the bound with every real block taken as complex (the complex mu's bound).
    d_scales, g_scales : ndarray, shape (n_blocks,)
        The scalings per block at the descent's optimum (``d`` of the last block 1; ``g`` 0 on complex blocks).
    delta : ndarray, complex, shape (n_w, n_z)
        The destabilizing perturbation (zeros when ``lower`` is 0).
    singularity : float
        ``sigma_min(I - M Delta) / (1 + sigma_max(M Delta))``: 0 up to round-off for a valid ``delta``.
    """

    name: str
    M: np.ndarray
    structure: BlockStructure
    upper: float
    lower: float
    upper_source: str
    complex_upper: float | None
    d_scales: np.ndarray
    g_scales: np.ndarray
    delta: np.ndarray
    singularity: float
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def gap(self) -> float:
        """Relative gap ``(upper - lower) / upper`` (0 when ``upper`` is 0)."""
        return (self.upper - self.lower) / self.upper if self.upper > 0 else 0.0

    def block_deltas(self) -> list[np.ndarray]:
        """The blocks of ``delta``, one matrix per block.

        Returns
        -------
        list of ndarray
            ``delta``'s block j, shaped (n_w_j, n_z_j).
        """
        return [self.delta[w, z] for w, z in zip(self.structure.w_slices(), self.structure.z_slices())]

    def to_json(self) -> dict:
        """A JSON-ready record (complex numbers as [re, im]).

        Returns
        -------
        dict
            Bounds, gap, scalings and the blocks of Delta.
        """
        def cx(a):
            a = np.asarray(a)
            return np.stack([a.real, a.imag], axis=-1).tolist()

        return {
            "name": self.name, "upper": self.upper, "lower": self.lower, "gap": self.gap,
            "upper_source": self.upper_source, "complex_upper": self.complex_upper,
            "blocks": [{"name": b.name, "kind": b.kind, "rows": b.n_w, "cols": b.n_z,
                        "d": float(d), "g": float(g), "delta": cx(dl)}
                       for b, d, g, dl in zip(self.structure.blocks, self.d_scales, self.g_scales, self.block_deltas())],
            "singularity": self.singularity, "notes": list(self.notes),
        }


def structure_of(items: list[tuple[str, int, int, str]]) -> BlockStructure:
    """A :class:`BlockStructure` from :func:`maglev_cli.spec.analysis.parse_blocks` items.

    Parameters
    ----------
    items : list of tuple
        ``(kind, n_w, n_z, name)`` per block.

    Returns
    -------
    BlockStructure
    """
    return BlockStructure.of([Block(name, kind, n_w, n_z) for kind, n_w, n_z, name in items])


def matrix_mu(M: np.ndarray, structure: BlockStructure, name: str = "matrix") -> MatrixMuResult:
    """Bounds on mu of a constant matrix, with their scalings and the destabilizing Delta, each checked.

    Parameters
    ----------
    M : array_like, complex, shape (n_z, n_w)
        The matrix seen by Delta (``z = M w``, ``w = Delta z``).
    structure : BlockStructure
        The blocks of Delta; ``structure.n_z`` rows and ``structure.n_w`` columns of M.
    name : str
        Name for messages and the record.

    Returns
    -------
    MatrixMuResult

    Raises
    ------
    SpecError
        If the matrix does not fit the block structure (key ``blocks``).
    AnalysisError
        If the returned Delta does not make ``I - M Delta`` singular (a numerical failure).
    """
    M = np.asarray(M, dtype=complex)
    if M.ndim != 2 or M.shape != (structure.n_z, structure.n_w):
        raise SpecError("blocks", f"the blocks need a {structure.n_z}x{structure.n_w} matrix (rows = the blocks' "
                                  f"columns, columns = the blocks' rows, as Delta is rows x cols), got "
                                  f"{'x'.join(map(str, M.shape))}")
    res = mu_bounds(M, structure)
    upper, lower = float(res.upper[0]), float(res.lower[0])
    source = "D,G" if bool(res.mixed_improved[0]) else "D"
    notes = []
    complex_upper = None
    if any(b.is_real for b in structure.blocks):
        complex_upper = float(mu_bounds(M, structure.complexified(), mixed=False).upper[0])
    if upper > 0 and (upper - lower) > LMI_GAP * upper and max(M.shape) <= LMI_MAX_SIDE:
        b = lmi_mixed_upper(M, structure, lo=max(lower, 0.0), hi=upper, rtol=1e-5)
        if b < upper * (1 - 1e-5):
            upper, source = max(b, lower), "LMI"
            notes.append("upper bound from the certified LMI (the descent's bound was looser)")
    delta = res.delta_worst[:, :, 0]
    singularity = 0.0
    if lower > 0:
        MD = M @ delta
        singularity = float(np.linalg.svd(np.eye(M.shape[0]) - MD, compute_uv=False)[-1]
                            / (1.0 + np.linalg.norm(MD, 2)))
        if singularity > 1e-8 or abs(np.linalg.norm(delta, 2) * lower - 1.0) > 1e-8:
            raise AnalysisError(f"mu of {name}: the destabilizing Delta fails its check (sigma_min(I - M Delta) = "
                                f"{singularity:.3g}); please report this matrix")
    elif upper > 0:
        notes.append("no destabilizing perturbation found (lower bound 0): with only real blocks mu may be 0 or "
                     "the real lower bound may have missed it")
    return MatrixMuResult(name, M, structure, upper, lower, source, complex_upper, res.d_scales[:, 0].copy(),
                          res.g_scales[:, 0].copy(), delta, singularity, tuple(notes))


def load_matrix(path: str | Path) -> np.ndarray:
    """A matrix from ``.npy`` (numpy), ``.csv`` (comma-separated) or ``.txt`` (whitespace-separated) file.

    Entries may be complex (``1+2j`` in the text files).

    Parameters
    ----------
    path : str or pathlib.Path
        The file.

    Returns
    -------
    ndarray, complex, 2-D

    Raises
    ------
    SpecError
        For a missing or unreadable file, or not a finite 2-D matrix (key ``--matrix``).
    """
    path = Path(path)
    if not path.is_file():
        raise SpecError("--matrix", f"{path} is not a file")
    try:
        if path.suffix.lower() == ".npy":
            M = np.load(path, allow_pickle=False)
        else:
            delim = "," if path.suffix.lower() == ".csv" else None
            text = path.read_text(encoding="utf-8").replace("i", "j").replace(" j", "j")
            rows = [r for r in text.splitlines() if r.strip() and not r.lstrip().startswith("#")]
            M = np.array([[complex(c.strip().replace(" ", "")) for c in (r.split(delim) if delim else r.split())]
                          for r in rows])
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise SpecError("--matrix", f"cannot read {path} as a matrix: {exc}") from None
    M = np.asarray(M)
    if M.ndim == 1:
        M = M[None, :]
    if M.ndim != 2 or M.size == 0 or not np.issubdtype(M.dtype, np.number):
        raise SpecError("--matrix", f"{path} must hold a 2-D numeric matrix, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise SpecError("--matrix", f"{path} has NaN or infinite entries")
    return M.astype(complex)


def mu_command(spec: Path | None, matrix: Path | None, blocks: str | None) -> MatrixMuResult:
    """``maglev mu``: the matrix and blocks from a spec and/or the options, then :func:`matrix_mu`.

    Parameters
    ----------
    spec : pathlib.Path, optional
        A ``maglev mu`` spec (:class:`~maglev_cli.spec.analysis.MatrixMuSpec`).
    matrix : pathlib.Path, optional
        A matrix file (:func:`load_matrix`), instead of the spec's ``matrix``.
    blocks : str, optional
        Block notation (``"r1,c1,f2x2"``), instead of the spec's ``blocks``.

    Returns
    -------
    MatrixMuResult

    Raises
    ------
    SpecError
        When neither a spec nor a matrix with blocks is given, or either is invalid.
    """
    name = "matrix"
    M = items = None
    if spec is not None:
        s = parse_analysis_spec(_read_text(spec), MatrixMuSpec, str(spec))
        name, M, items = s.name, np.array(s.matrix, dtype=complex), s.structure()
    if matrix is not None:
        M, name = load_matrix(matrix), (name if spec is not None else Path(matrix).stem)
    if blocks is not None:
        items = parse_blocks(blocks, "--blocks")
    if M is None or items is None:
        raise SpecError("--blocks" if M is not None else "--matrix",
                        "give a mu spec (matrix and blocks), or --matrix FILE and --blocks 'r1,c1,f2x2'")
    return matrix_mu(M, structure_of(items), name)


def format_mu(r: MatrixMuResult) -> list[str]:
    """Terminal lines of a :class:`MatrixMuResult`.

    Parameters
    ----------
    r : MatrixMuResult
        The result.

    Returns
    -------
    list of str
        The lines.
    """
    def c(z: complex) -> str:
        return f"{z.real:.6g}" if abs(z.imag) <= 1e-14 * max(abs(z), 1e-300) else f"{z.real:.6g}{z.imag:+.6g}j"

    kinds = {"real_scalar": "real scalar", "complex_scalar": "complex scalar", "complex_full": "full complex"}
    lines = [f"mu of {r.name} ({r.M.shape[0]}x{r.M.shape[1]}, {len(r.structure.blocks)} blocks)",
             f"  upper bound  {r.upper:.6g}   ({ {'D': 'D scalings', 'D,G': 'mixed D,G scalings', 'LMI': 'certified LMI'}[r.upper_source] })",
             f"  lower bound  {r.lower:.6g}   (destabilizing Delta below, sigma_max(Delta) = 1/lower)",
             f"  gap          {100 * r.gap:.3g} %"]
    if r.complex_upper is not None:
        lines.append(f"  complex mu   {r.complex_upper:.6g}   (upper bound with the real blocks taken as complex)")
    if r.lower > 0:
        lines.append(f"  stability margin  {1 / r.upper if r.upper > 0 else float('inf'):.6g} <= 1/mu <= "
                     f"{1 / r.lower:.6g}")
    lines.append("  block            size   d            g            Delta (worst)")
    for b, d, g, dl in zip(r.structure.blocks, r.d_scales, r.g_scales, r.block_deltas()):
        size = f"{b.n_w}x{b.n_z}"
        if r.lower == 0:
            dtext = "-"
        elif b.is_scalar:
            dtext = f"{c(complex(dl[0, 0]))} I{b.n_w if b.n_w > 1 else ''}"
        else:
            dtext = "[" + "; ".join(" ".join(c(complex(v)) for v in row) for row in dl) + f"]  (norm {np.linalg.norm(dl, 2):.4g})"
        lines.append(f"  {b.name:<8} {kinds[b.kind]:<15} {size:<6} {d:<12.6g} {g:<12.6g} {dtext}")
    if any(b.is_scalar and b.n_w > 1 for b in r.structure.blocks):
        lines.append("  (repeated scalar blocks: the bound used a full D (and G) block; d and g shown are summaries: "
                     "d the geometric mean of its scaling, g its mean eigenvalue)")
    if r.lower > 0:
        lines.append(f"  check: sigma_min(I - M Delta) / (1 + |M Delta|) = {r.singularity:.2e}")
    lines += [f"  note: {n}" for n in r.notes]
    return lines


# --------------------------------------------------------------------------- reduction


@dataclass(frozen=True)
class ReduceGivenResult:
    """A given system, its Hankel singular values and (with an order) its reduction.

    Attributes
    ----------
    name : str
        The system's name (spec ``name`` or ``references.<name>``).
    system : control.StateSpace
        The system as given.
    hsv : ndarray
        Hankel singular values, ``inf`` first for each unstable pole (kept whole).
    reduction : ReductionResult or None
        The reduced system with its error bound and achieved error (None: only the values).
    mu_full, mu_reduced : float or None
        For a reference controller: mu peak of the given and the reduced controller (the spec's analysis).
    """

    name: str
    system: object
    hsv: np.ndarray
    reduction: object | None = None
    mu_full: float | None = None
    mu_reduced: float | None = None
    stable_full: bool | None = None
    stable_reduced: bool | None = None


def _read_text(path: Path) -> str:
    """A spec file's text, or a SpecError (exit 2) saying why it cannot be read."""
    path = Path(path)
    if not path.is_file():
        raise SpecError("", f"spec file {path} does not exist")
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError("", f"cannot read {path}: {exc}") from None


def _method(method: str | None, default: str) -> str:
    m = default if method is None else method
    if m not in REDUCTION_ALIASES:
        raise SpecError("--method", f"unknown reduction method {m!r}; use balanced, residualize or hankel "
                                    f"(or {', '.join(REDUCTION_METHODS)})")
    return REDUCTION_ALIASES[m]


def reduce_command(source: Path, order: int | None, method: str | None, reference: str | None,
                   progress=lambda _line: None) -> ReduceGivenResult:
    """``maglev reduce``: a system from a reduce spec, or a reference controller of a design spec, reduced.

    Parameters
    ----------
    source : pathlib.Path
        A ``maglev reduce`` spec (:class:`~maglev_cli.spec.analysis.ReduceSystemSpec`) or a design spec
        (it has a ``plant``) whose ``references`` hold the controller.
    order : int, optional
        Target order (default: the spec's ``reduce.order``; none: only the Hankel singular values).
    method : str, optional
        ``balanced``, ``residualize``, ``hankel`` or a full method name (default: the spec's, else balanced).
    reference : str, optional
        For a design spec: the reference controller (needed when it has several).
    progress : callable
        Receives progress lines.

    Returns
    -------
    ReduceGivenResult

    Raises
    ------
    SpecError
        For a bad spec or option.
    ReductionError
        If the reduction fails its checks.
    """
    source = Path(source)
    text = _read_text(source)
    data = load_yaml(text, str(source))
    if isinstance(data, dict) and "plant" in data:
        return _reduce_reference(parse_spec(text, str(source)), order, method, reference, progress)
    if reference is not None:
        raise SpecError("--reference", f"{source} is a system spec, not a design spec with references")
    s = parse_analysis_spec(text, ReduceSystemSpec, str(source))
    sys_ = lti_system(s, "")
    return reduce_given(s.name, sys_, order if order is not None else s.reduce.order, _method(method, s.reduce.method))


def reduce_given(name: str, system, order: int | None, method: str, plant=None) -> ReduceGivenResult:
    """Hankel singular values of ``system`` and, with an ``order``, its reduction.

    Parameters
    ----------
    name : str
        For messages and the output.
    system : control.StateSpace
        Continuous-time system.
    order : int, optional
        Target order (None: only the Hankel singular values).
    method : str
        One of :data:`maglev_cli.post.reduce.METHODS`.
    plant : control.StateSpace, optional
        With a controller: the plant whose loop (``u = -K y``) must stay stable.

    Returns
    -------
    ReduceGivenResult

    Raises
    ------
    SpecError
        For a discrete-time system or an order above the system's (key ``--order``).
    ReductionError
        If the reduction fails its checks.
    """
    if system.dt not in (0, None):
        raise SpecError("", f"{name} is discrete-time; maglev reduce works on continuous-time systems")
    if order is not None and not 1 <= order <= system.nstates:
        raise SpecError("--order", f"{name} has {system.nstates} states; give an order from 1 to {system.nstates}")
    hsv = hankel_singular_values(system)
    red = None if order is None else reduce_system(system, method, order, plant=plant)
    return ReduceGivenResult(name, system, hsv, red)


def _reduce_reference(spec, order, method, reference, progress) -> ReduceGivenResult:
    names = list(spec.references)
    if reference is None:
        if len(names) != 1:
            raise SpecError("--reference", f"the spec has {len(names) or 'no'} references "
                                           f"({', '.join(names) or 'none'}); name one with --reference")
        reference = names[0]
    if reference not in spec.references:
        raise SpecError("--reference", f"no reference {reference!r} in the spec; it has {', '.join(names) or 'none'}")
    ref = spec.references[reference]
    K = lti_system(ref, f"references.{reference}")
    rspec = getattr(ref, "reduce", None)
    if order is None and rspec is not None:
        order = rspec.order
    meth = _method(method, rspec.method if rspec is not None else "balanced_truncation")
    plant = build_plant(spec)
    if K.ninputs != plant.system.noutputs or K.noutputs != plant.system.ninputs:
        raise SpecError(f"references.{reference}", f"controller is {K.noutputs}x{K.ninputs}; the plant needs "
                                                   f"{plant.system.ninputs}x{plant.system.noutputs} (u x y)")
    out = reduce_given(f"references.{reference}", K, order, meth, plant=plant.system)
    if out.reduction is None or spec.interconnection is None:
        return out
    gp = build_generalized_plant(spec, plant)
    if gp.structure is None or not gp.structure.blocks:
        return out
    grid = grid_settings(spec.analysis)
    progress(f"[reduce] mu of {reference} (full) ...")
    vf = verify_controller(gp, K, "full", **grid)
    progress(f"[reduce] mu of {reference} (reduced to {out.reduction.order}) ...")
    vr = verify_controller(gp, out.reduction.system, "reduced", **grid)
    return ReduceGivenResult(out.name, K, out.hsv, out.reduction, vf.mu_peak, vr.mu_peak, vf.closed_loop_stable,
                             vr.closed_loop_stable)


def format_reduce(r: ReduceGivenResult) -> list[str]:
    """Terminal lines of a :class:`ReduceGivenResult`.

    Parameters
    ----------
    r : ReduceGivenResult
        The result.

    Returns
    -------
    list of str
        The lines.
    """
    n = r.system.nstates
    lines = [f"{r.name}: {n} states, {r.system.ninputs} inputs, {r.system.noutputs} outputs",
             "  Hankel singular values (inf: an unstable pole, kept whole):"]
    finite = r.hsv[np.isfinite(r.hsv)]
    n_unstable = r.hsv.size - finite.size
    top = float(finite[0]) if finite.size else 1.0
    lines.append(f"    {'i':>3}  {'hsv':<12} {'hsv/hsv_1':<10}  bound 2 sum(hsv_j, j > i) of truncating to order i")
    for i, h in enumerate(r.hsv, start=1):
        # order i keeps the unstable part and i - n_unstable stable states
        bound = f"{2 * float(np.sum(finite[i - n_unstable:])):.4g}" if i >= n_unstable else "-"
        rel = f"{h / top:.3e}" if np.isfinite(h) and top > 0 else "-"
        lines.append(f"    {i:>3}  {h:<12.6g} {rel:<10}  {bound}")
    red = r.reduction
    if red is None:
        lines.append("  (give --order N to reduce)")
        return lines
    lines.append(f"  reduced to {red.order} states by {red.method}:")
    lines.append(f"    a-priori error bound  {red.error_bound:.6g}   (H-infinity norm of original - reduced)")
    lines.append(f"    error on the grid     {red.error_on_grid:.6g}   (achieved, a lower estimate of the norm)")
    lines.append(f"    any order-{red.order} approximation has error >= {red.error_lower_bound:.6g} "
                 "(first discarded Hankel singular value)")
    if red.closed_loop_max_real is not None:
        lines.append(f"    closed loop with the spec's plant: stable (largest pole real part {red.closed_loop_max_real:.4g})")
    if r.mu_full is not None:
        lines.append(f"    mu peak: given {r.mu_full:.4f}, reduced {r.mu_reduced:.4f}"
                     + ("" if r.stable_reduced else " (reduced closed loop unstable)"))
    return lines


def reduced_yaml(r: ReduceGivenResult) -> str:
    """The reduced system as a ``maglev reduce`` / reference spec (``ss`` form), YAML text.

    Parameters
    ----------
    r : ReduceGivenResult
        A result with a reduction.

    Returns
    -------
    str
        YAML with ``name``, ``source`` and ``ss: {A, B, C, D}``.
    """
    if r.reduction is None:
        raise SpecError("--order", "nothing to write without a reduction: give --order")
    mats = dict(zip("ABCD", abcd(r.reduction.system)))
    # flow-style rows (JSON is YAML); repr of a float round-trips exactly
    lines = [f"name: {r.name.replace('references.', '')}_r{r.reduction.order}",
             f"source: {json.dumps(f'maglev reduce: {r.reduction.method} of {r.name} to {r.reduction.order} states')}",
             "ss:"]
    for key, m in mats.items():
        rows = np.asarray(m, dtype=float).reshape(np.shape(m))
        lines.append(f"  {key}:" + ("" if rows.size else " []"))
        lines += [f"    - {json.dumps([float(v) for v in row])}" for row in rows if rows.size]
    return "\n".join(lines) + "\n"
