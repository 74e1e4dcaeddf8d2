"""Spec LTI forms -> python-control systems (the first step of the model stage).

The spec (:mod:`maglev_cli.spec.forms`) holds the forms as pure data; here
they become :class:`control.StateSpace` systems. Errors a form's numbers
cause (an improper transfer function, an unpaired complex root, sizes that do
not fit) are raised as :class:`~maglev_cli.errors.SpecError` naming the key
path of the form.

Entries may be expressions over named parameters (``"ki/m"``). With numbers
for every name the form is evaluated and realized as one of numbers
(:func:`lti_system`, the same realizations as before). With uncertain
parameters (:func:`parametric_system`) the form is realized with ``+ - * /``
only, so the exact LFT extraction (:func:`maglev_cli.model.parametric.parametric_lft`)
pulls the parameters out as real scalar blocks: ``ss`` and ``gain`` entry by
entry, ``tf`` and ``second_order`` as ``num(s) / den(s)`` in controllable
companion form, ``zpk`` and ``corners`` as a cascade of such sections of
degree <= 2; then a diagonal state scaling from the nominal matrices (a
constant similarity, so the LFT stays exact). The LFT at the middle of the ranges is checked against the numeric
realization there (frequency response to 1e-6).
"""

from __future__ import annotations

from typing import Any, Callable, Mapping

import control as ct
import numpy as np
import scipy.linalg

from maglev_cli import systems
from maglev_cli.errors import ModelError, SpecError
from maglev_cli.model.parametric import ParametricLft, UncertainParameter, UncertainScalar, parametric_lft
from maglev_cli.model.plants import unbalance
from maglev_cli.spec.expressions import ExpressionError, parse_expression
from maglev_cli.spec.forms import LTI_FORMS, DisturbanceFilterForm, LTISpec, form_entries, form_names

_CENTER_CHECK_RTOL = 1e-6  # LFT at the middle of the ranges vs the numeric realization there
_CHECK_OMEGA = np.logspace(-3, 6, 91)


def lti_system(form: LTISpec, key_path: str, values: Mapping[str, float] | None = None) -> ct.StateSpace:
    """Build the system a spec entry describes, with its ``factor`` applied.

    Parameters
    ----------
    form : LTISpec
        A spec entry with exactly one LTI form (a ``systems`` entry, a
        reference controller, or a plant given as an LTI form).
    key_path : str
        Dotted key path of the entry in the spec (``systems.W1``), for errors.
    values : mapping of str to float, optional
        Values of the names the form's expressions use (the plant's parameters).

    Returns
    -------
    control.StateSpace
        The system. A ``disturbance_filter`` gives its whole LFT: inputs
        ``[p; w]``, outputs ``[q; v]`` (:class:`~maglev_cli.model.plants.unbalance.UncertainFilter`).

    Raises
    ------
    SpecError
        If the form's numbers do not make a valid system, or an expression
        uses an unknown name or cannot be evaluated; the key path is
        ``<key_path>.<form>`` (for example ``systems.W1.tf``) or the entry's
        own (``plant.tf.den[0]``).
    """
    form = resolved_form(form, key_path, values or {})
    try:
        if form.ss is not None:
            sys = systems.state_space(form.ss.A, form.ss.B, form.ss.C, form.ss.D)
        elif form.tf is not None:
            sys = systems.transfer_function(form.tf.num, form.tf.den)
        elif form.zpk is not None:
            sys = systems.zero_pole_gain(form.zpk.zeros, form.zpk.poles, form.zpk.gain)
        elif form.corners is not None:
            sys = systems.corner_form(form.corners.gain, form.corners.zeros, form.corners.poles)
        elif form.second_order is not None:
            so = form.second_order
            wn, z = so.omega_n, so.damping
            if not (wn > 0 and z > 0):
                raise ModelError(f"omega_n and zeta must be positive, got omega_n = {wn:g}, zeta = {z:g}")
            sys = systems.transfer_function([so.gain * wn**2], [1.0, 2.0 * z * wn, wn**2])
        elif form.disturbance_filter is not None:
            sys = disturbance_filter(form.disturbance_filter).system  # inputs [p; w], outputs [q; v]
        else:
            sys = systems.static_gain(form.gain)
    except (ModelError, ValueError) as exc:
        given = next(k for k in LTI_FORMS if getattr(form, k) is not None)
        raise SpecError(f"{key_path}.{given}", str(exc)) from None
    return sys * form.factor if form.factor != 1.0 else sys


def _evaluator(key_path: str, values: Mapping[str, Any], known: str) -> Callable[[str, Any], Any]:
    """``ev(key, entry)``: the entry's value with ``values`` for the names; errors name the entry's key."""

    def ev(key: str, entry: Any) -> Any:
        if not isinstance(entry, str):
            return entry
        try:
            return parse_expression(entry).evaluate(values)
        except ExpressionError as exc:
            hint = f"; {known}" if "unknown name" in str(exc) else ""
            raise SpecError(f"{key_path}.{key}", f"{exc}{hint}") from None
        except ModelError as exc:  # an LFT scalar refusing an operation (a non-integer power)
            raise SpecError(f"{key_path}.{key}", str(exc)) from None

    return ev


def _known(values: Mapping[str, Any]) -> str:
    return (f"the names are the plant's parameters: {', '.join(sorted(values))}" if values else
            "names are parameters of a plant given as an LTI form (plant.parameters)")


def resolved_form(form: LTISpec, key_path: str, values: Mapping[str, float]) -> LTISpec:
    """The form with every expression replaced by its value.

    Parameters
    ----------
    form : LTISpec
        A spec entry with one LTI form.
    key_path : str
        Its key path, for errors.
    values : mapping of str to float
        Values of the names the expressions use.

    Returns
    -------
    LTISpec
        The same form with numbers only (the form itself when it has no expressions).

    Raises
    ------
    SpecError
        An unknown name or an expression that cannot be evaluated (division by
        zero, not a real number), naming the entry's key path.
    """
    if not form_names(form):
        return form
    ev = _evaluator(key_path, values, _known(values))
    entries = dict(form_entries(form))

    def val(key: str) -> Any:
        return ev(key, entries[key])

    def rows(prefix: str, mat) -> list:
        return [[val(f"{prefix}[{i}][{j}]") for j in range(len(r))] for i, r in enumerate(mat)]

    update: dict[str, Any] = {"factor": val("factor")}
    if form.ss is not None:
        update["ss"] = form.ss.model_copy(update={k: rows(f"ss.{k}", getattr(form.ss, k)) for k in "ABCD"})
    elif form.tf is not None:
        update["tf"] = form.tf.model_copy(update={k: [val(f"tf.{k}[{i}]") for i in range(len(getattr(form.tf, k)))]
                                                  for k in ("num", "den")})
    elif form.zpk is not None:
        roots = {k: [complex(val(f"zpk.{k}[{i}]")) for i in range(len(getattr(form.zpk, k)))] for k in ("zeros", "poles")}
        update["zpk"] = form.zpk.model_copy(update={**roots, "gain": val("zpk.gain")})
    elif form.corners is not None:
        c = form.corners
        update["corners"] = c.model_copy(update={"gain": val("corners.gain"),
                                                 **{k: [val(f"corners.{k}[{i}]") for i in range(len(getattr(c, k)))]
                                                    for k in ("zeros", "poles")}})
    elif form.second_order is not None:
        so = form.second_order
        upd = {"omega_n": val("second_order.omega_n"), "gain": val("second_order.gain")}
        if so.zeta is not None:
            upd["zeta"] = val("second_order.zeta")
        update["second_order"] = so.model_copy(update=upd)
    elif form.gain is not None:
        update["gain"] = rows("gain", form.gain) if isinstance(form.gain, list) else val("gain")
    return form.model_copy(update=update)


def parametric_system(form: LTISpec, key_path: str, uncertain: Mapping[str, UncertainParameter],
                      fixed: Mapping[str, float]) -> ParametricLft:
    """The LFT of a form whose expressions use uncertain parameters.

    Parameters
    ----------
    form : LTISpec
        A spec entry with one of the forms ``ss``, ``tf``, ``zpk``, ``corners``,
        ``second_order``, ``gain``.
    key_path : str
        Its key path (``plant``), for errors.
    uncertain : mapping of str to UncertainParameter
        The uncertain parameters, in block order.
    fixed : mapping of str to float
        Values of the other names.

    Returns
    -------
    ParametricLft
        Inputs ``[w_delta; u]``, outputs ``[z_delta; y]``, one real scalar block
        per uncertain parameter (repeated where the form needs it), verified
        by :func:`~maglev_cli.model.parametric.parametric_lft` at the corners
        and random points of the box.

    Raises
    ------
    SpecError
        Unknown names, expressions not rational in the uncertain parameters
        (a non-integer power), a division by zero at the nominal values, a
        range that makes a denominator zero, or an improper form.
    """
    if form.disturbance_filter is not None:
        raise SpecError(f"{key_path}.disturbance_filter", "a disturbance filter takes no parameters")
    names = set(uncertain)
    for key, entry in form_entries(form):
        if isinstance(entry, str):
            bad = parse_expression(entry).uncertain_powers(names)
            if bad:
                raise SpecError(f"{key_path}.{key}", f"{entry!r}: {bad[0]}; only + - * / and integer powers keep "
                                "the model an exact LFT (declare the derived quantity as the parameter)")
    nominal = {**fixed, **{k: p.nominal for k, p in uncertain.items()}}
    lti_system(form, key_path, nominal)  # unknown names, division by zero, improper forms: at the nominal values
    center = {**fixed, **{k: p.center for k, p in uncertain.items()}}
    reference = lti_system(form, key_path, center)
    scale = _state_scaling(*(np.asarray(x, dtype=float) for x in _matrices(form, key_path, center)[:3]))

    def builder(values):
        A, B, C, D = _matrices(form, key_path, values)
        n = len(A)
        A = [[A[i][j] * (scale[j] / scale[i]) for j in range(n)] for i in range(n)]
        B = [[x / scale[i] for x in B[i]] for i in range(n)]
        C = [[x * scale[j] for j, x in enumerate(row)] for row in C]
        return _as_arrays(A, B, C, D)

    try:
        lft = parametric_lft(builder, list(uncertain.values()), fixed)
    except ModelError as exc:
        culprit = next((k for k in uncertain if repr(k) in str(exc)), None)
        raise SpecError(f"{key_path}.parameters.{culprit}" if culprit else key_path, str(exc)) from None
    _check_center(lft, reference, key_path)
    return lft


def _as_arrays(A, B, C, D):
    n = len(A)
    m = len(D[0]) if D else 0
    p = len(D)
    out = []
    for mat, shape in ((A, (n, n)), (B, (n, m)), (C, (p, n)), (D, (p, m))):
        arr = np.empty(shape, dtype=object)
        for i in range(shape[0]):
            for j in range(shape[1]):
                arr[i, j] = mat[i][j]
        out.append(arr)
    return tuple(out)


def _state_scaling(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> list[float]:
    """Diagonal state scaling: balance the nominal A, then one common factor so that B and C have equal norms.

    A constant similarity, so the LFT stays exact; without it the companion
    form of ``ki / (m s^2 - ks)`` has entries from 1e-3 to 1e5, and tests on
    the generalized plant (stabilizability, the Riccati solvers) see its
    scale, not the system's.
    """
    n = A.shape[0]
    if n == 0 or not (np.all(np.isfinite(A)) and np.all(np.isfinite(B)) and np.all(np.isfinite(C))):
        return [1.0] * n
    _, (scale, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    scale = np.asarray(scale, dtype=float)
    nb = np.linalg.norm(B / scale[:, None])
    nc = np.linalg.norm(C * scale[None, :])
    if nb > 0 and nc > 0:
        scale = scale * np.sqrt(nb / nc)  # x = S x': B' = S^-1 B, C' = C S
    return [float(x) for x in scale]


def _check_center(lft: ParametricLft, reference: ct.StateSpace, key_path: str) -> None:
    """The LFT at delta = 0 must have the numeric realization's frequency response."""
    got = systems.frequency_response(lft.center, _CHECK_OMEGA)
    ref = systems.frequency_response(reference, _CHECK_OMEGA)
    # Relative to the largest response on the grid (a relative error at each frequency blows up at a zero).
    err = float(np.abs(got - ref).max() / max(np.abs(ref).max(), 1e-300))
    if not err <= _CENTER_CHECK_RTOL:
        raise SpecError(key_path, f"the uncertain realization differs from the numeric one by {err:.2e} "
                        "(relative) at the middle of the ranges; the companion form is ill-conditioned for this "
                        "system: write the plant as ss with the parameters in the matrices")


# ----------------------------------------------------------------------------- realizations with + - * / only


def _is_zero(x: Any) -> bool:
    return isinstance(x, (int, float)) and x == 0


def _mul(a: Any, b: Any) -> Any:
    return 0.0 if _is_zero(a) or _is_zero(b) else a * b


def _add(a: Any, b: Any) -> Any:
    if _is_zero(a):
        return b
    return a if _is_zero(b) else a + b


def _poly_mul(p: list, q: list) -> list:
    out: list = [0.0] * (len(p) + len(q) - 1)
    for i, a in enumerate(p):
        for j, b in enumerate(q):
            out[i + j] = _add(out[i + j], _mul(a, b))
    return out


def _factors_of_roots(roots: list) -> list[list]:
    """The real factors of prod(s - r): [1, -2 Re r, |r|^2] per conjugate pair (numbers), [1, -r] per real root."""
    factors: list[list] = []
    rest = [r for r in roots if isinstance(r, complex) and r.imag != 0]
    upper = [r for r in rest if r.imag > 0]
    lower = [r for r in rest if r.imag < 0]
    if len(upper) != len(lower):
        raise ModelError("complex roots must come in conjugate pairs")
    for r in upper:
        k = min(range(len(lower)), key=lambda i: abs(lower[i] - r.conjugate()))
        if abs(lower[k] - r.conjugate()) > 1e-9 * max(abs(r), 1.0):
            raise ModelError(f"complex root {r} has no conjugate partner")
        lower.pop(k)
        factors.append([1.0, -2.0 * r.real, abs(r) ** 2])
    for r in roots:
        if not (isinstance(r, complex) and r.imag != 0):
            factors.append([1.0, -(r.real if isinstance(r, complex) else r)])
    return factors


def _sections(gain: Any, zero_factors: list[list], pole_factors: list[list]) -> list[tuple[list, list]]:
    """Group the factors into proper sections num_k / den_k (each of degree <= 2), the gain on the first.

    Quadratic zero factors go to quadratic pole factors first, then to two linear pole
    factors multiplied together; linear zero factors fill what is left. A cascade of
    such sections stays well scaled where one companion form of the whole polynomial
    would not (the papers' weights and controllers have roots from 0.1 to 1e4 rad/s).
    """
    if sum(len(f) - 1 for f in zero_factors) > sum(len(f) - 1 for f in pole_factors):
        raise ModelError(f"improper zero-pole-gain system (more zeros than poles)")
    quad_p = [f for f in pole_factors if len(f) == 3]
    lin_p = [f for f in pole_factors if len(f) == 2]
    quad_z = [f for f in zero_factors if len(f) == 3]
    lin_z = [f for f in zero_factors if len(f) == 2]
    sections: list[tuple[list, list]] = []
    while quad_z:
        if quad_p:
            den = quad_p.pop(0)
        else:
            den = _poly_mul(lin_p.pop(0), lin_p.pop(0))
        sections.append((quad_z.pop(0), den))
    for den in quad_p + lin_p:
        num: list = [1.0]
        while lin_z and len(num) < len(den):
            num = _poly_mul(num, lin_z.pop(0))
        sections.append((num, den))
    if not sections:
        sections.append(([1.0], [1.0]))
    first_num, first_den = sections[0]
    sections[0] = ([_mul(gain, c) for c in first_num], first_den)
    return sections


def _siso_sections(form: LTISpec, ev: Callable[[str, Any], Any]) -> list[tuple[list, list]]:
    """The form as a cascade of sections num_k(s) / den_k(s) (tf, second_order: one section)."""
    if form.tf is not None:
        return [([ev(f"tf.num[{i}]", x) for i, x in enumerate(form.tf.num)],
                 [ev(f"tf.den[{i}]", x) for i, x in enumerate(form.tf.den)])]
    if form.zpk is not None:
        z = [ev(f"zpk.zeros[{i}]", x) for i, x in enumerate(form.zpk.zeros)]
        p = [ev(f"zpk.poles[{i}]", x) for i, x in enumerate(form.zpk.poles)]
        return _sections(ev("zpk.gain", form.zpk.gain), _factors_of_roots(z), _factors_of_roots(p))
    if form.corners is not None:
        # gain prod(1 + s/z) / prod(1 + s/p): factors [1/z, 1] (leading coefficients divide in the companion form)
        zf = [[1.0 / ev(f"corners.zeros[{i}]", x), 1.0] for i, x in enumerate(form.corners.zeros)]
        pf = [[1.0 / ev(f"corners.poles[{i}]", x), 1.0] for i, x in enumerate(form.corners.poles)]
        return _sections(ev("corners.gain", form.corners.gain), zf, pf)
    so = form.second_order
    wn = ev("second_order.omega_n", so.omega_n)
    zeta = ev("second_order.zeta", so.zeta) if so.zeta is not None else so.damping
    return [([_mul(ev("second_order.gain", so.gain), wn * wn)], [1.0, 2.0 * zeta * wn, wn * wn])]


def _matmul(X: list, Y: list) -> list:
    inner = len(Y)
    cols = len(Y[0]) if Y else 0
    out = []
    for row in X:
        acc = []
        for j in range(cols):
            v: Any = 0.0
            for k in range(inner):
                v = _add(v, _mul(row[k], Y[k][j]))
            acc.append(v)
        out.append(acc)
    return out


def _series(first: tuple, second: tuple) -> tuple:
    """second * first (first acts first): A = [A1 0; B2 C1 A2], B = [B1; B2 D1], C = [D2 C1, C2], D = D2 D1."""
    A1, B1, C1, D1 = first
    A2, B2, C2, D2 = second
    n1, n2 = len(A1), len(A2)
    B2C1 = _matmul(B2, C1) if n2 else []
    A = [list(A1[i]) + [0.0] * n2 for i in range(n1)] + [list(B2C1[i]) + list(A2[i]) for i in range(n2)]
    B = [list(r) for r in B1] + (_matmul(B2, D1) if n2 else [])
    C = [list(a) + list(b) for a, b in zip(_matmul(D2, C1) if n1 else [[] for _ in D2], C2 if n2 else [[] for _ in D2])]
    return A, B, C, _matmul(D2, D1)


def _companion(num: list, den: list) -> tuple[list, list, list, list]:
    """Controllable companion form of num(s)/den(s) written with + - * / on the coefficients."""
    while den and _is_zero(den[0]):
        den = den[1:]
    while num and _is_zero(num[0]):
        num = num[1:]
    if not den:
        raise ModelError("denominator is zero")
    n = len(den) - 1
    if len(num) > n + 1:
        raise ModelError(f"improper transfer function (numerator degree {len(num) - 1} > denominator degree {n})")
    lead = den[0]
    a = [x / lead if not _is_zero(x) else 0.0 for x in den[1:]]
    b = [0.0] * (n + 1 - len(num)) + [x / lead if not _is_zero(x) else 0.0 for x in num]
    d0 = b[0]
    A = [[0.0] * n for _ in range(n)]
    for j in range(n):
        A[0][j] = -a[j] if not _is_zero(a[j]) else 0.0
    for i in range(1, n):
        A[i][i - 1] = 1.0
    B = [[1.0 if i == 0 else 0.0] for i in range(n)]
    C = [[_add(b[j + 1], -_mul(a[j], d0) if not _is_zero(_mul(a[j], d0)) else 0.0) for j in range(n)]]
    return A, B, C, [[d0]]


def _matrices(form: LTISpec, key_path: str, values: Mapping[str, Any]) -> tuple[list, list, list, list]:
    """(A, B, C, D) as nested lists of the values' type (floats or LFT scalars), factor applied."""
    ev = _evaluator(key_path, values, _known(values))
    try:
        if form.ss is not None:
            mats = [[[ev(f"ss.{k}[{i}][{j}]", x) for j, x in enumerate(r)] for i, r in enumerate(getattr(form.ss, k))]
                    for k in "ABCD"]
            n = len(mats[0])
            p, m = len(mats[3]), len(mats[3][0]) if mats[3] else 0
            A, B, C, D = mats
            if not B and n == 0:
                B = []
            if not C and n == 0:
                C = [[] for _ in range(p)]
            if any(len(r) != n for r in A) or len(B) != n or any(len(r) != m for r in B) or len(C) != p \
                    or any(len(r) != n for r in C) or any(len(r) != m for r in D):
                raise ModelError("A must be n x n, B n x m, C p x n and D p x m")
        elif form.gain is not None:
            D = ([[ev(f"gain[{i}][{j}]", x) for j, x in enumerate(r)] for i, r in enumerate(form.gain)]
                 if isinstance(form.gain, list) else [[ev("gain", form.gain)]])
            A, B, C = [], [], [[] for _ in D]
        else:
            A, B, C, D = None, None, None, None
            for num, den in _siso_sections(form, ev):
                sec = _companion(num, den)
                A, B, C, D = sec if A is None else _series((A, B, C, D), sec)
    except ZeroDivisionError:
        raise SpecError(key_path, f"a corner frequency or leading coefficient is zero at {dict(values)}") from None
    except ModelError as exc:
        if any(isinstance(v, UncertainScalar) for v in values.values()):
            raise  # a range that makes a denominator zero: parametric_system names the parameter
        given = next(k for k in LTI_FORMS if getattr(form, k) is not None)
        raise SpecError(f"{key_path}.{given}", str(exc)) from None
    f = ev("factor", form.factor)
    if not (isinstance(f, float) and f == 1.0):
        C = [[_mul(f, x) for x in row] for row in C]
        D = [[_mul(f, x) for x in row] for row in D]
    return A, B, C, D


def disturbance_filter(form: DisturbanceFilterForm) -> unbalance.UncertainFilter:
    """Build the uncertain sinusoidal-disturbance filter a spec's ``disturbance_filter`` form describes.

    Parameters
    ----------
    form : DisturbanceFilterForm
        The form: nominal frequency (``omega0`` or ``speed_rpm``), radius ``r``,
        damping ``zeta``, feedthrough ``kappa``, ``channels``, ``time_varying``.

    Returns
    -------
    UncertainFilter
        The LFT of Dietz, Balini, Scherer, eq. (27)
        (:func:`maglev_cli.model.plants.unbalance.disturbance_filter`).

    Raises
    ------
    ModelError
        If the numbers give no valid filter (see the function above).
    """
    return unbalance.disturbance_filter(form.frequency, form.r, zeta=form.zeta, kappa=form.kappa,
                                        n_channels=form.channels, time_varying=form.time_varying)
