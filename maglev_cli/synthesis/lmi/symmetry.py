"""Channel symmetry of a generalized plant: two independent LMI problems of half the size.

A plant whose transfer matrix is unchanged when its channels are swapped in
pairs, ``Pi_out P(s) Pi_in = P(s)`` with permutation involutions that map each
signal group (p, w, u; q, z, y) to itself and permute p and q alike, has an
optimal LMI solution that is invariant too (the LMIs are convex and the
permuted solution of a solution is a solution, so their mean is one). In the
coordinates ``(e_i + e_j)/sqrt 2`` and ``(e_i - e_j)/sqrt 2`` of each swapped
pair the plant and every invariant variable are block diagonal: the problem
splits into an even and an odd problem, exactly, and the optimum of the whole
is the larger of the two. The repeated real block stays a repeated real block
(``p = delta q`` in any orthogonal coordinates applied to both), and the two
controllers together are a controller of the whole plant with the same
certificate (block-diagonal X, Y, D, G).

The 4-axis spindle (``specs/spindle.yaml``) has this symmetry: its two bearing
planes' x and y axes swap under the rotor's symmetry (equal stiffness, equal
gyroscopic coupling, equal weights per plane). Each half has 14 states and 2
channels, and an SDP of half the size costs about a tenth: the cost of an
interior-point iteration grows with the cube of the LMI size.

Why our own: no library we know of finds the symmetry of a state-space plant.
The permutations are found by matching the columns and rows of the transfer
matrix at a few complex points (never on the imaginary axis, so a lightly
damped filter does not dominate); the state transformation follows from the
linear equations ``T A = A T``, ``T B Pi_in = B``, ``Pi_out C = C T`` (unique
for a minimal realization); everything is re-checked before it is used, and a
plant without the symmetry is solved whole.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.linalg as sla

from maglev_cli.systems import abcd, response_at, state_space
from maglev_cli.synthesis.lmi.scaling import filter_states


@dataclass(frozen=True)
class Split:
    """A plant split into its even and odd halves, and how to join the halves' controllers.

    Attributes
    ----------
    halves : tuple of control.StateSpace
        The two generalized plants, inputs ``[p; w; u]``, outputs ``[q; z; y]`` each.
    sizes : tuple of tuple of int
        ``(n_p, n_y, n_u)`` of each half.
    V_p, V_u, V_y : ndarray
        Orthogonal input and output transformations, columns ``[even, odd]``
        (``p = V_p [p_even; p_odd]``, the same for q).
    """

    halves: tuple[ct.StateSpace, ct.StateSpace]
    sizes: tuple[tuple[int, int, int], tuple[int, int, int]]
    V_p: np.ndarray
    V_u: np.ndarray
    V_y: np.ndarray

    def controller(self, K_even: ct.StateSpace, K_odd: ct.StateSpace) -> ct.StateSpace:
        """The whole plant's controller ``u = V_u diag(K_even, K_odd) V_y' y``.

        Parameters
        ----------
        K_even, K_odd : control.StateSpace
            Controllers of the two halves.

        Returns
        -------
        control.StateSpace
            The block-diagonal controller in the plant's own channels.
        """
        (Ae, Be, Ce, De), (Ao, Bo, Co, Do) = abcd(K_even), abcd(K_odd)
        A = sla.block_diag(Ae, Ao)
        B = sla.block_diag(Be, Bo) @ self.V_y.T
        C = self.V_u @ sla.block_diag(Ce, Co)
        D = self.V_u @ sla.block_diag(De, Do) @ self.V_y.T
        return state_space(A, B, C, D)

    def multiplier(self, even: np.ndarray, odd: np.ndarray) -> np.ndarray:
        """A multiplier block (D or G) of the halves in the whole plant's uncertainty channels.

        Parameters
        ----------
        even, odd : ndarray
            The halves' matrices.

        Returns
        -------
        ndarray
            ``V_p diag(even, odd) V_p'``.
        """
        return self.V_p @ sla.block_diag(even, odd) @ self.V_p.T


def _points(A: np.ndarray) -> np.ndarray:
    """A few complex points off the imaginary axis, spread over the plant's range of pole magnitudes."""
    mags = np.abs(np.linalg.eigvals(A)) if A.size else np.ones(1)
    mags = mags[mags > 0]
    lo, hi = (float(mags.min()), float(mags.max())) if mags.size else (1.0, 1.0)
    w = np.geomspace(max(lo, 1e-6), max(hi, lo, 1e-6), 4)
    return w * (0.7 + 0.6j)


def _match(H: np.ndarray, tol: float) -> list[list[int]]:
    """Groups of equal columns of H (shape (rows, cols)), each list a group of column indices."""
    cols = H.shape[1]
    scale = max(float(np.abs(H).max()), 1e-300)
    groups, seen = [], np.zeros(cols, dtype=bool)
    for j in range(cols):
        if seen[j]:
            continue
        same = [k for k in range(cols) if not seen[k] and np.max(np.abs(H[:, k] - H[:, j]), initial=0.0) <= tol * scale]
        seen[same] = True
        groups.append(same)
    return groups


def _involution(pairs: dict[int, int], n: int) -> np.ndarray | None:
    perm = np.arange(n)
    for i, j in pairs.items():
        perm[i] = j
    return perm if np.array_equal(perm[perm], np.arange(n)) else None


def find_split(P: ct.StateSpace, n_p: int, n_y: int, n_u: int, tol: float = 1e-9) -> Split | None:
    """The even/odd halves of ``P`` under a pairwise channel swap, or None if it has no such symmetry.

    The swap of the measurements y is found first, from rows of ``P_yu`` equal
    after a permutation of u; then every other input and output is matched to
    the one whose response it must equal. The split is used only if the
    permuted plant equals the plant (transfer matrix at the test points,
    relative ``tol``), the state map T solves its equations to ``1e-8`` and
    ``T^2 = I``, T keeps the filter states (those q sees) among themselves, and
    each half keeps at least one channel of every kind.

    Parameters
    ----------
    P : control.StateSpace
        Generalized plant, inputs ``[p; w; u]``, outputs ``[q; z; y]``.
    n_p : int
        Uncertainty channels (one repeated real block; 0 for a nominal problem).
    n_y, n_u : int
        Measurements and controls.
    tol : float
        Relative tolerance of the transfer-matrix matches.

    Returns
    -------
    Split or None
        The halves, or None when the plant has no such symmetry.
    """
    A, B, C, D = abcd(P)
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    n_w, n_z = m - n_p - n_u, p - n_p - n_y
    if n == 0 or n_y < 2 or n_u < 2:
        return None
    H = response_at(A, B, C, D, _points(A))  # (p, m, F)
    ins = np.repeat(np.arange(3), [n_p, n_w, n_u])  # group of each input: p, w, u
    outs = np.repeat(np.arange(3), [n_p, n_z, n_y])
    y_rows, u_cols = np.arange(p - n_y, p), np.arange(m - n_u, m)
    # Candidate swaps of y: rows of P_yu whose multisets of entries agree (the u permutation is still unknown).
    Hyu = H[np.ix_(y_rows, u_cols)]
    sig = np.sort(np.abs(Hyu), axis=1).reshape(n_y, -1)  # row signatures, invariant to column permutations
    groups = _match(sig.T, 1e-6)
    if any(len(g) > 2 for g in groups) or all(len(g) == 1 for g in groups):
        return None
    sigma_out, sigma_in = -np.ones(p, dtype=int), -np.ones(m, dtype=int)
    for g in groups:
        a, b = (g[0], g[-1])
        sigma_out[y_rows[a]], sigma_out[y_rows[b]] = y_rows[b], y_rows[a]
    # Propagate: an input column j maps to the column k with H[sigma(rows), k] = H[rows, j] on the rows known so far,
    # and an output row i to the row k with H[k, sigma(cols)] = H[i, cols] on the known columns.
    scale = max(float(np.abs(H).max()), 1e-300)
    for _ in range(4):
        rows = np.flatnonzero(sigma_out >= 0)
        for j in np.flatnonzero(sigma_in < 0):
            cand = [k for k in range(m) if ins[k] == ins[j]
                    and np.max(np.abs(H[sigma_out[rows], k] - H[rows, j])) <= tol * scale]
            if len(cand) == 1:
                sigma_in[j] = cand[0]
        cols = np.flatnonzero(sigma_in >= 0)
        for i in np.flatnonzero(sigma_out < 0):
            cand = [k for k in range(p) if outs[k] == outs[i]
                    and np.max(np.abs(H[k, sigma_in[cols]] - H[i, cols])) <= tol * scale]
            if len(cand) == 1:
                sigma_out[i] = cand[0]
        if np.all(sigma_in >= 0) and np.all(sigma_out >= 0):
            break
    if np.any(sigma_in < 0) or np.any(sigma_out < 0):
        return None
    if _involution(dict(enumerate(sigma_in)), m) is None or _involution(dict(enumerate(sigma_out)), p) is None:
        return None
    if not np.array_equal(sigma_in[:n_p], sigma_out[:n_p]):  # p and q permuted alike keeps p = delta q
        return None
    if np.max(np.abs(H[sigma_out][:, sigma_in] - H)) > tol * scale:
        return None
    Pi_in, Pi_out = np.eye(m)[:, sigma_in], np.eye(p)[:, sigma_out]  # (H Pi_in)[:, j] = H[:, sigma_in[j]]
    T = _state_map(A, B, C, Pi_in, Pi_out)
    if T is None:
        return None
    return _halves(A, B, C, D, T, sigma_in, sigma_out, n_p, n_y, n_u, n_w, n_z)


def _state_map(A, B, C, Pi_in, Pi_out) -> np.ndarray | None:
    """T with ``T A = A T``, ``T B Pi_in = B``, ``Pi_out C = C T``, ``T^2 = I`` (None if there is none)."""
    n = A.shape[0]
    I = np.eye(n)
    M = B @ Pi_in
    # vec(T A - A T) = (A' kron I - I kron A) vec T; vec(T M) = (M' kron I) vec T; vec(C T) = (I kron C) vec T.
    # Each block of equations weighted by its data's size (A spans 1e7 on the spindle, B and C 1).
    wa, wb, wc = (1.0 / max(float(np.abs(X).max()), 1e-300) for X in (A, B, C))
    K = np.vstack([wa * (np.kron(A.T, I) - np.kron(I, A)), wb * np.kron(M.T, I), wc * np.kron(I, C)])
    rhs = np.concatenate([np.zeros(n * n), wb * B.reshape(-1, order="F"), wc * (Pi_out.T @ C).reshape(-1, order="F")])
    vec, *_ = sla.lstsq(K, rhs, lapack_driver="gelsy")
    T = vec.reshape((n, n), order="F")
    # A swap of channels is usually a swap of states (a model built channel by channel): the least-squares T is then
    # a signed permutation up to the rounding of the data, and is replaced by it when that one solves the equations.
    R = np.round(T)
    if np.all(np.isin(R, (-1.0, 0.0, 1.0))) and np.array_equal(np.abs(R).sum(axis=0), np.ones(n)) \
            and np.abs(R - T).max() < 1e-3:
        T = R
    tol = 1e-9

    def rel(X, Y):
        return float(np.abs(X - Y).max(initial=0.0)) / max(float(np.abs(Y).max(initial=0.0)), 1e-300)

    if max(rel(T @ A, A @ T), rel(T @ M, B), rel(C @ T, Pi_out.T @ C)) > tol:
        return None
    if np.max(np.abs(T @ T - I)) > tol:
        return None
    return T


def _eigenbasis(T: np.ndarray, sign: float) -> np.ndarray:
    """Orthonormal basis of the range of ``I + sign T`` (the eigenspace of T for eigenvalue ``sign``)."""
    U, s, _ = np.linalg.svd(np.eye(T.shape[0]) + sign * T)
    return U[:, s > 1e-8 * max(float(s[0]), 1.0)] if s.size else U


def _channel_basis(sigma: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Even and odd orthonormal bases of the channels ``idx`` under the swap ``sigma`` (columns in the full space)."""
    size = sigma.size
    even, odd, done = [], [], set()
    for i in idx:
        if i in done:
            continue
        j = int(sigma[i])
        e = np.zeros(size)
        if j == i:
            e[i] = 1.0
            even.append(e)
        else:
            e[i] = e[j] = np.sqrt(0.5)
            o = np.zeros(size)
            o[i], o[j] = np.sqrt(0.5), -np.sqrt(0.5)
            even.append(e)
            odd.append(o)
        done.update((i, j))
    return tuple(np.array(v).T if v else np.zeros((size, 0)) for v in (even, odd))


def _halves(A, B, C, D, T, sigma_in, sigma_out, n_p, n_y, n_u, n_w, n_z) -> Split | None:
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    # The filter states (and the rest) are split separately, so each half keeps Theorem 2's structure.
    f = filter_states(A, C[:n_p], 1e-13 * max(np.abs(A).max(), 1.0)) if n_p else np.zeros(0, dtype=int)
    rest = np.setdiff1d(np.arange(n), f)
    if f.size and (np.abs(T[np.ix_(f, rest)]).max(initial=0.0) > 1e-9 or np.abs(T[np.ix_(rest, f)]).max(initial=0.0) > 1e-9):
        return None
    W = {+1: [], -1: []}
    for idx in (rest, f):
        if idx.size == 0:
            continue
        Tsub = T[np.ix_(idx, idx)]
        for sign in (+1, -1):
            E = np.zeros((n, 0))
            basis = _eigenbasis(Tsub, sign)
            if basis.shape[1]:
                E = np.zeros((n, basis.shape[1]))
                E[idx] = basis
            W[sign].append(E)
    We, Wo = np.hstack(W[+1]), np.hstack(W[-1])
    if We.shape[1] + Wo.shape[1] != n:
        return None
    Wfull = np.hstack([We, Wo])
    Winv = np.linalg.inv(Wfull)
    groups_in = np.split(np.arange(m), np.cumsum([n_p, n_w])[:2])
    groups_out = np.split(np.arange(p), np.cumsum([n_p, n_z])[:2])
    bases_in = [_channel_basis(sigma_in, g) for g in groups_in]
    bases_out = [_channel_basis(sigma_out, g) for g in groups_out]
    halves, sizes = [], []
    ne = We.shape[1]
    for h, sl in ((0, slice(0, ne)), (1, slice(ne, n))):
        Vin = np.hstack([b[h] for b in bases_in])
        Vout = np.hstack([b[h] for b in bases_out])
        k = [b[h].shape[1] for b in bases_in]
        ko = [b[h].shape[1] for b in bases_out]
        if k[0] != ko[0] or min(k[1], k[2], ko[1], ko[2]) < 1:
            return None
        Ah = (Winv @ A @ Wfull)[sl, sl]
        halves.append(state_space(Ah, (Winv @ B @ Vin)[sl], Vout.T @ C @ Wfull[:, sl], Vout.T @ D @ Vin))
        sizes.append((k[0], ko[2], k[2]))
    # The halves must not see each other: the off-diagonal parts vanish for an exact symmetry.
    At = Winv @ A @ Wfull
    if np.abs(At[:ne, ne:]).max(initial=0.0) > 1e-9 * max(np.abs(A).max(), 1.0) or \
            np.abs(At[ne:, :ne]).max(initial=0.0) > 1e-9 * max(np.abs(A).max(), 1.0):
        return None
    V_p = np.hstack(bases_in[0])[groups_in[0]]
    V_u = np.hstack(bases_in[2])[groups_in[2]]
    V_y = np.hstack(bases_out[2])[groups_out[2]]
    split = Split(tuple(halves), tuple(sizes), V_p, V_u, V_y)
    # Last check: the halves together reproduce the plant's transfer matrix.
    s_pts = _points(A)
    Vi = [np.hstack([b[h] for b in bases_in]) for h in (0, 1)]
    Vo = [np.hstack([b[h] for b in bases_out]) for h in (0, 1)]
    H = response_at(A, B, C, D, s_pts)
    joined = sum(np.einsum("ij,jkf,lk->ilf", Vo[h], response_at(*abcd(halves[h]), s_pts), Vi[h]) for h in (0, 1))
    if np.max(np.abs(joined - H)) > 1e-8 * max(float(np.abs(H).max()), 1e-300):
        return None
    return split
