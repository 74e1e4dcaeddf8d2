"""Shared pieces of the mu bounds: block-structure layout, scalings, small vector helpers.

Every bound in :mod:`maglev_cli.mu` works on stacks of matrices, one per
frequency, shaped (F, n_z, n_w).  ``Layout`` turns a block structure into 0/1
incidence matrices so that per-block sums, norms and scalings are matrix
products over the whole stack instead of Python loops over blocks.
"""

from __future__ import annotations

import numpy as np

from maglev_cli.uncertainty import BlockStructure

# log d is kept within +-LOG_D_MAX: an optimal D that runs off to infinity
# (a reducible M, e.g. block triangular) is approximated by d = exp(+-23) ~ 1e10,
# which keeps D M D^-1 representable and the bound within ~1e-10 of its infimum.
LOG_D_MAX = 23.0
# |g| of the mixed bound is kept below sinh(30) ~ 5e12 for the same reason.
ASINH_G_MAX = 30.0
# Temperatures of the smoothed maximum, in units of log(sigma^2) for the complex
# bound and of beta^2 / beta_0^2 for the mixed one.  The smoothed value exceeds
# the true maximum by at most t log(n), so the last stage is tight to ~1e-6.
TEMPERATURES = (3e-2, 3e-3, 3e-4, 3e-5, 3e-6)
# From this many blocks (none a repeated scalar) the bounds take their settings for
# large matrices, where an O(n^3) decomposition per frequency, not Python overhead,
# is the cost (upper: the Gram-matrix descent; lower: eigenpairs tracked from the
# power iteration instead of a full eigendecomposition).  The papers' structures
# have 2 to 5 blocks.
MANY_BLOCKS = 8


class Layout:
    """Index bookkeeping of a block structure for vectorized block operations.

    Parameters
    ----------
    structure : BlockStructure
        The block structure of Delta; sets ``nb`` (number of blocks), ``nz``,
        ``nw`` and the 0/1 incidence matrices ``Ez`` (nz, nb) and ``Ew`` (nw, nb).
    """

    def __init__(self, structure: BlockStructure):
        blocks = structure.blocks
        self.nb = len(blocks)
        self.nz, self.nw = structure.n_z, structure.n_w
        zs, ws = structure.z_slices(), structure.w_slices()
        # Ez[i, j] = 1 if z entry i belongs to block j (same for Ew and w).
        self.Ez = np.zeros((self.nz, self.nb))
        self.Ew = np.zeros((self.nw, self.nb))
        for j, (sz, sw) in enumerate(zip(zs, ws)):
            self.Ez[sz, j] = 1.0
            self.Ew[sw, j] = 1.0
        self.is_real = np.array([b.is_real for b in blocks])
        self.is_cscalar = np.array([b.kind == "complex_scalar" for b in blocks])
        self.is_full = np.array([not b.is_scalar for b in blocks])
        # Scalar blocks (real or complex) occupy equally many z and w entries:
        # zi[k] and wi[k] are matching positions, Es[k, j] says which block.
        sc = [j for j, b in enumerate(blocks) if b.is_scalar]
        self.zi = np.concatenate([np.arange(zs[j].start, zs[j].stop) for j in sc]).astype(int) if sc else np.zeros(0, int)
        self.wi = np.concatenate([np.arange(ws[j].start, ws[j].stop) for j in sc]).astype(int) if sc else np.zeros(0, int)
        self.Es = np.zeros((self.zi.size, self.nb))
        k = 0
        for j in sc:
            n = blocks[j].n_z
            self.Es[k:k + n, j] = 1.0
            k += n
        # real-block positions among the scalar positions
        self.s_real = (self.Es @ self.is_real.astype(float)) > 0 if self.zi.size else np.zeros(0, bool)
        self.full_z = self.Ez[:, self.is_full].sum(axis=1) > 0
        self.full_w = self.Ew[:, self.is_full].sum(axis=1) > 0
        self.any_real = bool(self.is_real.any())
        # Repeated scalar blocks (r > 1): (block, z indices, w indices, r, is_real).
        # Their upper-bound scalings are full matrices (see mu_shapes).
        self.rep = [(j, np.arange(zs[j].start, zs[j].stop), np.arange(ws[j].start, ws[j].stop), b.n_z, b.is_real)
                    for j, b in enumerate(blocks) if b.is_scalar and b.n_z > 1]


def scale(M: np.ndarray, lay: Layout, x: np.ndarray, Ks=None) -> np.ndarray:
    """D_z M D_w^-1 for log-scalings x (A, nb) on a stack M (A, nz, nw).

    With ``Ks`` (one (A, r, r) factor per repeated scalar block, see
    :mod:`.mu_shapes`), those blocks are scaled by T_j = d_j K_j instead of d_j I.

    Parameters
    ----------
    M : ndarray, complex, shape (A, nz, nw)
        Stack of matrices (one per frequency or per candidate).
    lay : Layout
        Layout of the block structure.
    x : ndarray, shape (A, nb)
        Log-scalings ``log d_j`` per block.
    Ks : sequence of ndarray, shape (A, r, r), optional
        Shape factors of the repeated scalar blocks, in the order of ``lay.rep``;
        None or empty for scalar scalings only.

    Returns
    -------
    ndarray, complex, shape (A, nz, nw)
        The scaled stack ``D_z M D_w^-1``.
    """
    Ms = np.exp(x @ lay.Ez.T)[:, :, None] * M * np.exp(-(x @ lay.Ew.T))[:, None, :]
    if Ks:
        for (_, zi, wi, _, _), K in zip(lay.rep, Ks):
            Ms[:, zi, :] = K @ Ms[:, zi, :]
            Ms[:, :, wi] = Ms[:, :, wi] @ np.linalg.inv(K)
    return Ms


def blk_norm(v, E):
    """Per-block Euclidean norms of stacked vectors v (..., n) -> (..., nb).

    Parameters
    ----------
    v : ndarray, shape (..., n)
        Stacked (complex) vectors.
    E : ndarray, shape (n, nb)
        0/1 incidence matrix of entries to blocks (``Layout.Ez`` or ``Layout.Ew``).

    Returns
    -------
    ndarray, shape (..., nb)
        Euclidean norm of each block's part of ``v``.
    """
    return np.sqrt((np.abs(v) ** 2) @ E)


def normalize(v):
    """Normalize stacked vectors to unit Euclidean norm (zero vectors stay zero).

    Parameters
    ----------
    v : ndarray, shape (..., n)
        Stacked vectors.

    Returns
    -------
    unit : ndarray, shape (..., n)
        ``v / |v|`` along the last axis (``v`` itself where ``|v| = 0``).
    norm : ndarray, shape (...)
        The norms ``|v|``.
    """
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0), n[..., 0]


def matvec(M, v):
    """Stacked matrix-vector products ``M v``.

    Parameters
    ----------
    M : ndarray, shape (..., m, n)
        Stack of matrices.
    v : ndarray, shape (..., n)
        Stack of vectors (broadcast against ``M``).

    Returns
    -------
    ndarray, shape (..., m)
        ``M @ v`` for each stacked pair.
    """
    return (M @ v[..., None])[..., 0]


def struct_norm(delta, lay):
    """sigma_max of a block-diagonal delta = max of its block norms.

    Parameters
    ----------
    delta : ndarray, shape (..., nw, nz)
        Stacked structured perturbations (``w = delta z``).
    lay : Layout
        Layout of the block structure of ``delta``.

    Returns
    -------
    ndarray, shape (...)
        Largest block norm (spectral norm; Euclidean norm for a block with
        one row or column) per stacked perturbation.
    """
    out = np.zeros(delta.shape[:-2])
    for j in range(lay.nb):
        wj = np.flatnonzero(lay.Ew[:, j] > 0)
        zj = np.flatnonzero(lay.Ez[:, j] > 0)
        blk = delta[..., wj[:, None], zj[None, :]]
        if blk.shape[-1] == 1 or blk.shape[-2] == 1:
            nj = np.linalg.norm(blk.reshape(blk.shape[:-2] + (-1,)), axis=-1)
        else:
            nj = np.linalg.norm(blk, ord=2, axis=(-2, -1))
        out = np.maximum(out, nj)
    return out


def many_blocks(lay: Layout) -> bool:
    """True for the structures that take the large-structure settings (see ``MANY_BLOCKS``).

    Parameters
    ----------
    lay : Layout
        Layout of the block structure.

    Returns
    -------
    bool
        At least ``MANY_BLOCKS`` blocks and no repeated scalar block.
    """
    return lay.nb >= MANY_BLOCKS and not lay.rep
