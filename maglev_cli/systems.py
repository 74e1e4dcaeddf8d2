"""Small helpers over python-control ``StateSpace``.

Construction from the spec forms (state space, transfer function,
zero-pole-gain, corner-frequency form, static gain), the time-base tests
(:func:`is_discrete`, :func:`sample_time`), float ``A, B, C, D`` arrays of a
system (:func:`abcd`), a vectorized frequency response shaped (out, in, freq)
as the design conventions ask (:func:`frequency_response`,
:func:`response_at`) and its largest singular value (:func:`sigma_max`), the
H-infinity norm through SLICOT AB13DD, stability tests, the negative-feedback
loop ``u = K (r - y)`` (:func:`negative_feedback`), the lower LFT of a
generalized plant with a controller (:func:`lower_lft`) and the upper LFT
with a constant perturbation (:func:`upper_lft`). These are the one
copy of each for the whole package (ground floor: imports only
:mod:`maglev_cli.errors`).

python-control's time base: ``dt = 0`` continuous, ``dt = None`` unspecified
(treated as continuous here), ``dt = True`` discrete without a numeric sample
time, ``dt > 0`` discrete with that sample time in seconds.

python-control's own ``frequency_response`` is per-system and returns
(out, in, freq) too, but evaluates through a general path that is slow for
the thousands of points a mu analysis needs. Here small systems take one LU
per frequency on a (F, n, n) stack; larger ones are reduced once to real
Schur form and solved on it in O(n^2) per frequency, batched (see
``_schur_response`` for why that form and not Hessenberg or modal).
"""

from __future__ import annotations

from typing import Sequence

import control as ct
import numpy as np
import scipy.linalg
import slycot

from maglev_cli.errors import ModelError


def state_space(A, B, C, D, dt: float | None = None) -> ct.StateSpace:
    """Build a StateSpace from matrices, checking every dimension.

    Parameters
    ----------
    A, B, C, D : array_like
        State-space matrices; ``A`` square, ``B`` (n, m), ``C`` (p, n), ``D`` (p, m).
        A system without states may pass empty ``A``, ``B``, ``C``.
    dt : float, optional
        Sample time of a discrete system; ``None`` for continuous time.

    Returns
    -------
    control.StateSpace
    """
    A = np.atleast_2d(np.asarray(A, dtype=float)) if np.size(A) else np.zeros((0, 0))
    D = np.atleast_2d(np.asarray(D, dtype=float))
    n = A.shape[0]
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ModelError(f"A must be square, got shape {A.shape}")
    p, m = D.shape
    B = np.asarray(B, dtype=float).reshape(n, -1) if n else np.zeros((0, m))
    C = np.asarray(C, dtype=float).reshape(-1, n) if n else np.zeros((p, 0))
    if B.shape != (n, m):
        raise ModelError(f"B must be {n}x{m} (states x inputs of D), got {B.shape}")
    if C.shape != (p, n):
        raise ModelError(f"C must be {p}x{n} (outputs of D x states), got {C.shape}")
    for label, mat in (("A", A), ("B", B), ("C", C), ("D", D)):
        if not np.all(np.isfinite(mat)):
            raise ModelError(f"{label} has non-finite entries")
    if dt is None:
        return ct.ss(A, B, C, D)
    return ct.ss(A, B, C, D, dt)


def static_gain(value) -> ct.StateSpace:
    """A static (stateless) system ``y = value * u``; scalar or matrix.

    Parameters
    ----------
    value : float or array_like, shape (p, m)
        The gain (a scalar is a 1x1 system).

    Returns
    -------
    control.StateSpace
        A system without states and ``D = value``.
    """
    D = np.atleast_2d(np.asarray(value, dtype=float))
    return state_space(np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0)), D)


def transfer_function(num: Sequence[float], den: Sequence[float]) -> ct.StateSpace:
    """SISO system from polynomial coefficients (highest power first).

    Parameters
    ----------
    num : sequence of float
        Numerator coefficients, highest power of ``s`` first (leading zeros ignored).
    den : sequence of float
        Denominator coefficients, highest power first.

    Returns
    -------
    control.StateSpace
        A state-space realization (a zero static gain for a zero numerator).

    Raises
    ------
    ModelError
        If the transfer function is improper or the denominator is zero.
    """
    num = np.trim_zeros(np.asarray(num, dtype=float), "f")
    den = np.trim_zeros(np.asarray(den, dtype=float), "f")
    if den.size == 0:
        raise ModelError("denominator is zero")
    if num.size == 0:
        return static_gain(0.0)
    if num.size > den.size:
        raise ModelError(
            f"improper transfer function (numerator degree {num.size - 1} > denominator degree {den.size - 1})"
        )
    return ct.ss(ct.tf(num, den))


def zero_pole_gain(zeros: Sequence[complex], poles: Sequence[complex], gain: float) -> ct.StateSpace:
    """SISO system ``gain * prod(s - z) / prod(s - p)``.

    Complex zeros and poles must come in conjugate pairs. The realization is
    a cascade of first- and second-order sections, which keeps the entries
    well scaled for systems like the paper's controllers (gain 1e9, poles
    from 0.1 to 1200 rad/s) where expanding the polynomials would not.

    Parameters
    ----------
    zeros : sequence of complex
        Zeros (rad/s), complex ones in conjugate pairs.
    poles : sequence of complex
        Poles (rad/s), complex ones in conjugate pairs; at least as many as zeros.
    gain : float
        The gain ``k`` of ``k prod(s - z) / prod(s - p)`` (not the DC gain).

    Returns
    -------
    control.StateSpace

    Raises
    ------
    ModelError
        If a complex root has no conjugate partner or there are more zeros than poles.
    """
    zeros = _conjugate_closed(zeros, "zeros")
    poles = _conjugate_closed(poles, "poles")
    if len(zeros) > len(poles):
        raise ModelError(f"improper zero-pole-gain system ({len(zeros)} zeros > {len(poles)} poles)")
    z_sections = _real_sections(zeros)
    p_sections = _real_sections(poles)
    # Pair numerator sections with denominator sections of the same degree where possible.
    sys = static_gain(float(gain))
    z_by_deg = {1: [s for s in z_sections if len(s) == 2], 2: [s for s in z_sections if len(s) == 3]}
    for den in p_sections:
        deg = len(den) - 1
        if z_by_deg[deg]:
            num = z_by_deg[deg].pop()
        elif deg == 2 and z_by_deg[1]:
            num = np.concatenate([[0.0], z_by_deg[1].pop()])
        else:
            num = np.zeros(deg + 1)
            num[-1] = 1.0
        sys = ct.series(sys, ct.ss(ct.tf(num, den)))
    leftover = z_by_deg[1] + z_by_deg[2]
    if leftover:
        # Numerator sections left over (second-order zeros with first-order poles): rebuild from the full polynomials.
        return ct.ss(ct.tf(float(gain) * np.real(np.poly(zeros)), np.real(np.poly(poles))))
    return sys


def corner_form(gain: float, zeros: Sequence[float], poles: Sequence[float]) -> ct.StateSpace:
    """SISO system ``gain * prod(1 + s/z_k) / prod(1 + s/p_k)`` from corner frequencies (rad/s).

    This is how the papers write their weights, e.g. eq. (6) of the beam
    paper. Negative corners give right-half-plane roots.

    Parameters
    ----------
    gain : float
        DC gain (the value at s = 0).
    zeros : sequence of float
        Corner frequencies of the numerator factors (rad/s), nonzero.
    poles : sequence of float
        Corner frequencies of the denominator factors (rad/s), nonzero.

    Returns
    -------
    control.StateSpace
    """
    zeros = [float(z) for z in zeros]
    poles = [float(p) for p in poles]
    if any(z == 0 for z in zeros) or any(p == 0 for p in poles):
        raise ModelError("corner frequencies must be nonzero (use zpk for roots at s = 0)")
    k = float(gain) * np.prod(poles) / np.prod(zeros) if zeros or poles else float(gain)
    return zero_pole_gain([-z for z in zeros], [-p for p in poles], k)


def _conjugate_closed(roots: Sequence[complex], label: str) -> np.ndarray:
    roots = np.asarray(roots, dtype=complex)
    if roots.size == 0:
        return roots
    scale = np.maximum(np.abs(roots), 1.0)
    for r in roots[np.abs(roots.imag) > 1e-12 * scale]:
        if np.min(np.abs(roots - np.conj(r))) > 1e-9 * max(abs(r), 1.0):
            raise ModelError(f"{label}: complex value {r} has no conjugate partner")
    return roots


def _real_sections(roots: np.ndarray) -> list[np.ndarray]:
    """Monic real polynomials of degree 1 or 2 whose product has the given roots."""
    remaining = list(roots)
    sections = []
    while remaining:
        r = remaining.pop(0)
        if abs(r.imag) <= 1e-12 * max(abs(r), 1.0):
            sections.append(np.array([1.0, -r.real]))
        else:
            partner = int(np.argmin([abs(x - np.conj(r)) for x in remaining]))
            remaining.pop(partner)
            sections.append(np.array([1.0, -2.0 * r.real, abs(r) ** 2]))
    return sections


def is_discrete(sys) -> bool:
    """Whether a system is discrete-time (python-control ``dt`` neither 0 nor None).

    ``dt = True`` (discrete, sample time unspecified) counts as discrete;
    ``dt = None`` (unspecified time base) counts as continuous.

    Parameters
    ----------
    sys : control.LTI
        Any python-control system (StateSpace, TransferFunction).

    Returns
    -------
    bool
    """
    return sys.dt not in (None, 0)


def sample_time(sys) -> float | None:
    """Numeric sample time of a discrete system, None otherwise.

    None for a continuous system (``dt = 0``), an unspecified time base
    (``dt = None``) and a discrete system without a numeric sample time
    (``dt = True``): where a formula needs the sample time (``z = exp(j w
    dt)``, Nyquist, unit-circle stability), such a system is treated as
    continuous, as every module here always did.

    Parameters
    ----------
    sys : control.LTI
        Any python-control system.

    Returns
    -------
    float or None
        ``float(sys.dt)`` when it is a positive number of seconds.
    """
    dt = sys.dt
    if dt in (None, 0) or dt is True:
        return None
    return float(dt)


def abcd(sys, *, finite: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``A, B, C, D`` of a system as float64 arrays (copies, safe to modify).

    Parameters
    ----------
    sys : control.StateSpace
        The system; another python-control system (TransferFunction) is
        converted with ``control.ss`` first.
    finite : bool
        Check that every entry is finite.

    Returns
    -------
    A, B, C, D : numpy.ndarray

    Raises
    ------
    ModelError
        With ``finite``, if a matrix has a NaN or infinite entry.
    """
    if not isinstance(sys, ct.StateSpace):
        sys = ct.ss(sys)
    mats = tuple(np.array(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
    if finite:
        for name, M in zip("ABCD", mats):
            if not np.all(np.isfinite(M)):
                raise ModelError(f"the system matrix {name} has non-finite entries")
    return mats  # type: ignore[return-value]


def frequency_response(sys: ct.StateSpace, omega: np.ndarray) -> np.ndarray:
    """Frequency response ``C (j w I - A)^-1 B + D`` at every ``omega``.

    For a discrete system (``sys.dt`` set) it is evaluated at ``z = exp(j w dt)``.

    Parameters
    ----------
    sys : control.StateSpace
    omega : ndarray, shape (F,)
        Frequencies in rad/s.

    Returns
    -------
    ndarray, shape (outputs, inputs, F), complex
    """
    omega = np.asarray(omega, dtype=float)
    dt = sample_time(sys)
    s = 1j * omega if dt is None else np.exp(1j * omega * dt)
    return response_at(sys.A, sys.B, sys.C, sys.D, s)


def response_at(A, B, C, D, s) -> np.ndarray:
    """``C (s I - A)^-1 B + D`` at every complex point of ``s``, as (outputs, inputs, len(s)).

    The one batched evaluation every module uses (continuous: ``s = j omega``;
    discrete: ``s = z = exp(j omega dt)``). Small problems (at most
    ``_DENSE_MAX_ORDER`` states, or fewer than ``_DENSE_MAX_POINTS`` points)
    take a stacked dense solve of ``(s I - A) X = B``; larger ones are reduced
    once to real Schur form and solved on it in O(n^2) per point
    (:func:`_schur_response`).

    Parameters
    ----------
    A, B, C, D : array_like
        State-space matrices, ``A`` (n, n), ``B`` (n, m), ``C`` (p, n), ``D`` (p, m).
    s : complex or array_like of complex, shape (F,)
        Points of the complex plane.

    Returns
    -------
    ndarray, complex, shape (p, m, F)
        The transfer matrix at each point.
    """
    A, B, C, D = (np.asarray(x, dtype=float) for x in (A, B, C, D))
    s = np.atleast_1d(np.asarray(s, dtype=complex))
    n = A.shape[0]
    if n == 0:
        return np.repeat(D[:, :, None].astype(complex), s.size, axis=2)
    if n <= _DENSE_MAX_ORDER or s.size < _DENSE_MAX_POINTS:
        return _dense_response(A, B, C, D, s)
    return _schur_response(A, B, C, D, s)


# Below these sizes the stacked dense LU is as fast as the Schur route (whose reduction costs about
# 25 n^3 once, the price of some 75 dense solves); the beam's, ball's and stage's loops stay on it.
_DENSE_MAX_ORDER = 48
_DENSE_MAX_POINTS = 64
# Diagonal blocks of the blocked back substitution; work per point ~ n b^2 / 3 for the blocks against
# n^2 m / 2 for the (shared, BLAS-3) off-diagonal updates.
_SCHUR_BLOCK = 8
# Complex entries of the (n, points, m) work array per chunk of points (16 bytes each: 32 MiB).
_CHUNK_ENTRIES = 2_000_000


def _dense_response(A, B, C, D, s):
    """Stacked LU of ``(s_k I - A)``, one per point: O(n^3) per point, exact reference for the tests."""
    n = A.shape[0]
    lhs = s[:, None, None] * np.eye(n)[None] - A[None]
    X = np.linalg.solve(lhs, np.broadcast_to(B.astype(complex), (s.size,) + B.shape))
    return np.moveaxis(C[None] @ X + D[None], 0, -1)


def _schur_response(A, B, C, D, s):
    """Frequency response on the real Schur form of ``A``, batched over the points.

    ``A`` is balanced (a diagonal similarity by powers of two, LAPACK gebal: exact, and it keeps
    the orthogonal reduction's backward error relative to each entry's own scale on graded plants
    such as the beam's, which mixes 1e-7 and 1e9), then ``A = Q T Q^T`` with T quasi upper
    triangular (``scipy.linalg.schur``, LAPACK dgees: backward stable, unlike a modal form whose
    accuracy depends on the eigenvector condition). ``(s I - T) X = Q^T B`` is solved by block back
    substitution: the off-diagonal blocks of ``s I - T`` do not depend on s, so their updates are
    one real matrix product for all points at once; only the small diagonal blocks (size
    ``_SCHUR_BLOCK``, never splitting a 2x2 bump) are solved per point by a stacked LU. Why not a
    Hessenberg form: its solves need an LU per point that touches the whole O(n^2) matrix in a
    Python-level loop of n steps, while the triangular form lets the shared part run as BLAS-3. When
    the system has fewer outputs than inputs the dual (transpose) is evaluated. Cost: ~25 n^3 once,
    then ~n^2 min(m, p) per point instead of n^3 / 3.
    """
    p, m = D.shape
    if p < m:
        return np.swapaxes(_schur_response(A.T, C.T, B.T, D.T, s), 0, 1)
    n = A.shape[0]
    Ab, (scale, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    Bb = B / scale[:, None]
    Cb = C * scale[None, :]
    T, Q = scipy.linalg.schur(Ab, output="real")
    Bt = Q.T @ Bb
    Ct = Cb @ Q
    # Block boundaries; a boundary inside a 2x2 bump (T[k, k-1] != 0) moves one row down.
    edges = [0]
    while edges[-1] < n:
        e = min(edges[-1] + _SCHUR_BLOCK, n)
        if e < n and T[e, e - 1] != 0.0:
            e += 1
        edges.append(e)
    out = np.empty((p, m, s.size), dtype=complex)
    chunk = max(1, _CHUNK_ENTRIES // max(n * m, 1))
    for lo in range(0, s.size, chunk):
        sk = s[lo : lo + chunk]
        F = sk.size
        X = np.empty((n, F, m), dtype=complex)
        # Real view (n, 2 F m): a real matrix times the interleaved real/imaginary parts is one real GEMM.
        Xr = X.reshape(n, F * m).view(float)
        for i in range(len(edges) - 2, -1, -1):
            a, b = edges[i], edges[i + 1]
            rhs = np.empty((b - a, F, m), dtype=complex)
            rhs[:] = Bt[a:b, None, :]
            if b < n:
                rhs.reshape(b - a, F * m).view(float)[:] += T[a:b, b:] @ Xr[b:]
            blk = sk[:, None, None] * np.eye(b - a)[None] - T[a:b, a:b][None]
            X[a:b] = np.moveaxis(np.linalg.solve(blk, np.moveaxis(rhs, 0, 1)), 1, 0)
        H = (Ct @ Xr).view(complex).reshape(p, F, m)
        out[:, :, lo : lo + F] = np.moveaxis(H, 1, 2) + D[:, :, None]
    return out


def sigma_max(H_omega: np.ndarray) -> np.ndarray:
    """Largest singular value at each frequency of an (out, in, F) array.

    Parameters
    ----------
    H_omega : ndarray, shape (out, in, F)
        A frequency response.

    Returns
    -------
    ndarray, shape (F,)
        ``sigma_max(H(j omega))`` per frequency.
    """
    return np.linalg.svd(np.moveaxis(H_omega, -1, 0), compute_uv=False)[:, 0]


def hinf_norm(sys: ct.StateSpace, tol: float = 1e-10, *, poles: np.ndarray | None = None) -> tuple[float, float]:
    """H-infinity norm and peak frequency of a stable system (SLICOT AB13DD).

    Parameters
    ----------
    sys : control.StateSpace
        The system (continuous or discrete).
    tol : float
        Relative tolerance of AB13DD.
    poles : ndarray, optional
        The system's poles (:func:`poles_of`) when the caller has them already (their test for poles on the
        stability boundary is then not computed again: 3 % of an order-160 H-infinity design).

    Returns
    -------
    norm : float
        ``inf`` if the system has poles on the imaginary axis (or unit circle).
    omega_peak : float
        Frequency in rad/s where the norm is attained.
    """
    n, m, p = sys.nstates, sys.ninputs, sys.noutputs
    dt = sample_time(sys)
    discrete = dt is not None
    if n == 0:
        return float(np.linalg.norm(np.asarray(sys.D, dtype=float), 2)), 0.0
    poles = poles_of(sys) if poles is None else np.asarray(poles)
    if (discrete and np.any(np.abs(np.abs(poles) - 1) < 1e-12)) or (
        not discrete and np.any(np.abs(poles.real) < 1e-14 * np.maximum(1, np.abs(poles)))
    ):
        return float("inf"), 0.0
    gpeak, fpeak = slycot.ab13dd(
        "D" if discrete else "C", "I", "S", "D", n, m, p,
        np.asarray(sys.A, float), np.eye(n), np.asarray(sys.B, float),
        np.asarray(sys.C, float), np.asarray(sys.D, float), tol,
    )
    # slycot returns the norm and the peak frequency as plain floats (0 frequency for a DC peak).
    norm, freq = float(gpeak), float(fpeak)
    if discrete:
        freq = freq / dt
    return norm, freq


def poles_of(sys: ct.StateSpace) -> np.ndarray:
    """Eigenvalues of A after diagonal balancing.

    Controllers from H-infinity synthesis can have entries from 1e-1 to 1e14;
    unbalanced, LAPACK's eigenvalues of such matrices can be wrong by whole
    units (a stable loop reported unstable). Balancing (LAPACK gebal through
    scipy) is a similarity, so the eigenvalues are the same, computed better.

    Parameters
    ----------
    sys : control.StateSpace
        The system (continuous or discrete).

    Returns
    -------
    ndarray, complex, shape (n,)
        The poles (empty for a system without states).
    """
    A = np.asarray(sys.A, dtype=float)
    if A.size == 0:
        return np.zeros(0, dtype=complex)
    Ab, _ = scipy.linalg.matrix_balance(A, permute=True)
    return np.linalg.eigvals(Ab)


def invariant_zeros(sys: ct.StateSpace) -> np.ndarray:
    """Finite invariant zeros of a state-space system, square or not.

    SLICOT AB08ND reduces the system matrix to a regular pencil whose
    generalized eigenvalues are the invariant zeros. python-control's
    ``zeros()`` calls it with slycot's default workspace, which is too small
    for some shapes (1 state, 3 inputs, 3 outputs: "illegal value: ldwork");
    here the workspace is sized by AB08ND's documented bound, with room to spare.

    Parameters
    ----------
    sys : control.StateSpace
        The system (continuous or discrete).

    Returns
    -------
    ndarray, complex
        The finite invariant zeros (empty without states or without zeros).

    Raises
    ------
    ModelError
        If SLICOT rejects the system (non-finite matrices).
    """
    A, B, C, D = (np.array(x, dtype=float, order="F") for x in abcd(sys))
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    if n == 0 or m == 0 or p == 0:
        return np.zeros(0, dtype=complex)
    if not all(np.all(np.isfinite(x)) for x in (A, B, C, D)):
        raise ModelError("invariant zeros: the system has non-finite entries")
    # AB08ND: LDWORK >= max(min(p,m) + max(3m-1, n), min(p,n) + max(3p-1, n+p, n+m)); four times that plus slack.
    need = max(min(p, m) + max(3 * m - 1, n), min(p, n) + max(3 * p - 1, n + p, n + m), 1)
    try:
        out = slycot.ab08nd(n, m, p, A, B, C, D, equil="N", tol=0.0, ldwork=4 * need + 64)
    except (slycot.exceptions.SlycotError, ValueError) as exc:
        raise ModelError(f"invariant zeros: SLICOT AB08ND failed: {exc}") from None
    nu, Af, Bf = out[0], out[8], out[9]
    if nu == 0:
        return np.zeros(0, dtype=complex)
    z = scipy.linalg.eigvals(Af[:nu, :nu], Bf[:nu, :nu])
    return z[np.isfinite(z)]


def max_real_pole(sys: ct.StateSpace) -> float:
    """Largest real part of the poles (continuous) or largest pole modulus minus one (discrete).

    Parameters
    ----------
    sys : control.StateSpace
        The system (continuous or discrete).

    Returns
    -------
    float
        ``max Re(p)`` (rad/s) or ``max |p| - 1``; ``-inf`` without states.
    """
    if sys.nstates == 0:
        return -np.inf
    poles = poles_of(sys)
    if sample_time(sys) is not None:
        return float(np.max(np.abs(poles)) - 1.0)
    return float(np.max(poles.real))


def is_stable(sys: ct.StateSpace, margin: float = 1e-9) -> bool:
    """True if every pole lies strictly inside the stability region (by ``margin``).

    Parameters
    ----------
    sys : control.StateSpace
        The system (continuous or discrete).
    margin : float
        Required distance: ``max_real_pole(sys) < -margin``.

    Returns
    -------
    bool
    """
    return max_real_pole(sys) < -margin


def negative_feedback(plant, controller) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Closed loop ``u = K e``, ``e = r - y`` of plant G and controller K, as arrays.

    The papers' convention (design notes): K maps the error to the control,
    ``S = (I + G K)^-1``. Works for continuous or discrete realizations alike
    (same algebra). With ``M = (I + Dk Dg)^-1``,
    ``u = M (Ck xk - Dk Cg xg + Dk r)`` and

    ``A = [[Ag - Bg M Dk Cg, Bg M Ck], [-Bk (Cg - Dg M Dk Cg), Ak - Bk Dg M Ck]]``,
    ``B = [[Bg M Dk], [Bk (I - Dg M Dk)]]``,
    ``C = [Cg - Dg M Dk Cg, Dg M Ck]``, ``D = Dg M Dk`` (from r to y).

    Parameters
    ----------
    plant, controller : control.StateSpace or tuple of arrays (A, B, C, D)
        Plant G (n_u inputs, n_y outputs) and controller K (n_y inputs,
        n_u outputs); other python-control systems are converted with
        ``control.ss``.

    Returns
    -------
    tuple of numpy.ndarray
        ``(A, B, C, D)`` of the closed loop from r to y, states ``[xg; xk]``.

    Raises
    ------
    ModelError
        Non-finite matrices, dimensions that do not form a loop, or a loop
        that is not well posed (``I + Dk Dg`` singular).
    """
    Ag, Bg, Cg, Dg = plant if isinstance(plant, tuple) else abcd(plant, finite=True)
    Ak, Bk, Ck, Dk = controller if isinstance(controller, tuple) else abcd(controller, finite=True)
    ny, nu = Dg.shape
    if Dk.shape != (nu, ny):
        raise ModelError(f"controller is {Dk.shape[0]}x{Dk.shape[1]}, plant is {ny}x{nu}: the controller must map y to u")
    L = np.eye(nu) + Dk @ Dg
    if np.linalg.cond(L) > 1e12:
        raise ModelError("the loop I + Dk Dg is singular: the feedback loop is not well posed")
    M = np.linalg.inv(L)
    MDk = M @ Dk
    A = np.block([[Ag - Bg @ MDk @ Cg, Bg @ M @ Ck], [-Bk @ (Cg - Dg @ MDk @ Cg), Ak - Bk @ Dg @ M @ Ck]])
    B = np.vstack([Bg @ MDk, Bk @ (np.eye(ny) - Dg @ MDk)])
    C = np.hstack([Cg - Dg @ MDk @ Cg, Dg @ M @ Ck])
    D = Dg @ MDk
    return A, B, C, D


def upper_lft(M: ct.StateSpace, Delta, *, ill_posed: str | None = None) -> ct.StateSpace:
    """Upper LFT ``F_u(M, Delta)`` with a constant ``Delta``: ``p = Delta q`` on the first channels of M.

    With inputs ``[p; w]`` and outputs ``[q; z]`` (``n_p`` = size of Delta),
    ``p = (I - Delta D_qp)^-1 Delta (C_q x + D_qw w)``; the result maps w to z
    on the same states as M (continuous or discrete, as M).

    Parameters
    ----------
    M : control.StateSpace
        System with inputs ``[p; w]`` and outputs ``[q; z]``.
    Delta : array_like, shape (n_p, n_p)
        Constant real perturbation.
    ill_posed : str, optional
        Message of the error raised when the loop is not well posed (the
        caller's words for its perturbation); a generic one by default.

    Returns
    -------
    control.StateSpace
        The closed loop ``w -> z``.

    Raises
    ------
    ModelError
        If ``I - Delta D_qp`` is singular (condition number above 1e12): the
        loop is not well posed at this Delta.
    """
    Delta = np.atleast_2d(np.asarray(Delta, dtype=float)) if np.size(Delta) else np.zeros((0, 0))
    n_p = Delta.shape[0]
    A, B, C, D = abcd(M)
    Bp, Bw = B[:, :n_p], B[:, n_p:]
    Cq, Cz = C[:n_p], C[n_p:]
    Dqp, Dqw, Dzp, Dzw = D[:n_p, :n_p], D[:n_p, n_p:], D[n_p:, :n_p], D[n_p:, n_p:]
    S = np.eye(n_p) - Delta @ Dqp
    if n_p and np.linalg.cond(S) > 1e12:
        raise ModelError(ill_posed or "the upper LFT is not well posed (I - Delta D_qp singular)")
    Px = np.linalg.solve(S, Delta @ Cq) if n_p else np.zeros((0, A.shape[0]))
    Pw = np.linalg.solve(S, Delta @ Dqw) if n_p else np.zeros((0, Bw.shape[1]))
    return state_space(A + Bp @ Px, Bw + Bp @ Pw, Cz + Dzp @ Px, Dzw + Dzp @ Pw, sample_time(M))


def lower_lft(P: ct.StateSpace, K: ct.StateSpace, n_y: int, n_u: int) -> ct.StateSpace:
    """Lower LFT ``F_l(P, K) = P11 + P12 K (I - P22 K)^-1 P21``.

    The last ``n_u`` inputs of ``P`` are the controls, the last ``n_y``
    outputs are the measurements; ``K`` maps measurements to controls.

    Parameters
    ----------
    P : control.StateSpace
        Generalized plant, inputs ``[w; u]`` and outputs ``[z; y]``.
    K : control.StateSpace
        Controller ``u = K y`` (n_u outputs, n_y inputs), same time domain as ``P``.
    n_y : int
        Number of measurements (last outputs of ``P``).
    n_u : int
        Number of controls (last inputs of ``P``).

    Returns
    -------
    control.StateSpace
        The closed loop from ``w`` to ``z``, states ``[x_P; x_K]``.

    Raises
    ------
    ModelError
        If ``K`` has the wrong size or ``P`` and ``K`` differ in time domain.
    """
    if K.ninputs != n_y or K.noutputs != n_u:
        raise ModelError(f"controller is {K.noutputs}x{K.ninputs}, the plant needs {n_u}x{n_y}")
    A, B, C, D = abcd(P)
    Ak, Bk, Ck, Dk = abcd(K)
    nw = P.ninputs - n_u
    nz = P.noutputs - n_y
    B1, B2 = B[:, :nw], B[:, nw:]
    C1, C2 = C[:nz], C[nz:]
    D11, D12, D21, D22 = D[:nz, :nw], D[:nz, nw:], D[nz:, :nw], D[nz:, nw:]
    # u = Ck xk + Dk y, y = C2 x + D21 w + D22 u  ->  u = R (Ck xk + Dk C2 x + Dk D21 w), R = (I - Dk D22)^-1
    R = np.linalg.solve(np.eye(n_u) - Dk @ D22, np.eye(n_u))
    Ru_x = R @ Dk @ C2
    Ru_xk = R @ Ck
    Ru_w = R @ Dk @ D21
    y_x = C2 + D22 @ Ru_x
    y_xk = D22 @ Ru_xk
    y_w = D21 + D22 @ Ru_w
    Acl = np.block([[A + B2 @ Ru_x, B2 @ Ru_xk], [Bk @ y_x, Ak + Bk @ y_xk]])
    Bcl = np.vstack([B1 + B2 @ Ru_w, Bk @ y_w])
    Ccl = np.hstack([C1 + D12 @ Ru_x, D12 @ Ru_xk])
    Dcl = D11 + D12 @ Ru_w
    dt = sample_time(P)
    if (sample_time(K) is not None) != (dt is not None):
        raise ModelError("plant and controller must both be continuous or both discrete")
    return state_space(Acl, Bcl, Ccl, Dcl, dt)

