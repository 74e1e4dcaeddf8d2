"""Named-signal assembly of the generalized plant.

The spec names signals instead of indices: free inputs (exogenous and
control), block outputs ``y_b = G_b(u_b)`` and sums. Every signal resolves to
a linear map of the stacked block outputs Y and free inputs W,
``signal = Ly Y + Lw W``; the block inputs are then ``U = F Y + H W`` and,
with the stacked blocks ``x' = A x + B U, Y = C x + D U``, the interconnection
is solved in closed form, ``U = (I - F D)^-1 (F C x + H W)``.

python-control's ``interconnect`` does the same job, but its errors name
internal signal indices; here each error names the spec key.

The channels are ordered as the design conventions ask: uncertainty
channels first in w and z in block-structure order, then the remaining
exogenous inputs and errors, then control (inputs) and measurements (outputs).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import control as ct
import numpy as np

from maglev_cli.errors import SpecError
from maglev_cli.spec import SIGNAL_DECL, SIGNAL_REF, InterconnectionSpec, UncertaintyBlockSpec
from maglev_cli.systems import state_space
from maglev_cli.uncertainty import Block, BlockStructure


@dataclass(frozen=True)
class GeneralizedPlant:
    """The open-loop interconnection P with its channel partition.

    Inputs are ``[w; u]`` and outputs ``[z; y]``; the first ``structure.n_w``
    entries of w and ``structure.n_z`` of z are the channels of the blocks
    of ``structure`` (when there is one), in block order.
    """

    system: ct.StateSpace
    n_w: int
    n_u: int
    n_z: int
    n_y: int
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    structure: BlockStructure | None = None
    performance_blocks: tuple[int, ...] = ()

    @property
    def robust_stability_blocks(self) -> tuple[int, ...]:
        """Indices of the uncertainty blocks that are not performance blocks."""
        if self.structure is None:
            return ()
        return tuple(i for i in range(len(self.structure.blocks)) if i not in self.performance_blocks)


@dataclass(frozen=True)
class _Signal:
    width: int
    Ly: np.ndarray  # (width, total block outputs)
    Lw: np.ndarray  # (width, total free inputs)


def _decl(text: str) -> tuple[str, int]:
    m = SIGNAL_DECL.match(text)
    return m["name"], int(m["n"]) if m["n"] else 1


def assemble(
    spec: InterconnectionSpec,
    systems: Mapping[str, ct.StateSpace],
    uncertainty: Sequence[UncertaintyBlockSpec] = (),
    key: str = "interconnection",
) -> GeneralizedPlant:
    """Assemble the generalized plant from a named-signal interconnection.

    Parameters
    ----------
    spec : InterconnectionSpec
        Blocks, sums, free inputs and outputs.
    systems : mapping
        System name (as used in ``spec.blocks[*].system``) to StateSpace; the
        plant is ``"plant"``.
    uncertainty : sequence of UncertaintyBlockSpec
        Block structure: each block's w is an exogenous signal and its z an error signal.
    key : str
        Key path of the interconnection in the spec, for messages.

    Returns
    -------
    GeneralizedPlant
        P with inputs ``[exogenous; control]`` and outputs ``[errors;
        measurements]``, its signal names and block structure.

    Raises
    ------
    SpecError
        Unknown signal or system, width mismatch, cyclic sums, an algebraic
        loop without a unique solution, or a block structure that does not
        cover the channels.
    """
    free: dict[str, tuple[int, int]] = {}  # name -> (offset in W, width)
    offset = 0
    for group in ("exogenous", "control"):
        for i, text in enumerate(getattr(spec, group)):
            name, width = _decl(text)
            if name in free:
                raise SpecError(f"{key}.{group}[{i}]", f"signal {name!r} declared twice")
            free[name] = (offset, width)
            offset += width
    n_free = offset

    # Stack the block systems.
    block_out: dict[str, tuple[int, int]] = {}
    stacked = []
    y_offset = 0
    for i, conn in enumerate(spec.blocks):
        if conn.system not in systems:
            raise SpecError(
                f"{key}.blocks[{i}].system", f"unknown system {conn.system!r}; known: {', '.join(sorted(systems))}"
            )
        if conn.output in free or conn.output in block_out or conn.output in spec.sums:
            raise SpecError(f"{key}.blocks[{i}].output", f"signal {conn.output!r} is defined more than once")
        sys = systems[conn.system]
        block_out[conn.output] = (y_offset, sys.noutputs)
        y_offset += sys.noutputs
        stacked.append(sys)
    n_y_all = y_offset
    for name in spec.sums:
        if name in free:
            raise SpecError(f"{key}.sums.{name}", f"signal {name!r} is also a free input")

    cache: dict[str, _Signal] = {}

    def signal(name: str, where: str, stack: tuple[str, ...] = ()) -> _Signal:
        if name in cache:
            return cache[name]
        if name in free:
            off, width = free[name]
            Lw = np.zeros((width, n_free))
            Lw[:, off : off + width] = np.eye(width)
            sig = _Signal(width, np.zeros((width, n_y_all)), Lw)
        elif name in block_out:
            off, width = block_out[name]
            Ly = np.zeros((width, n_y_all))
            Ly[:, off : off + width] = np.eye(width)
            sig = _Signal(width, Ly, np.zeros((width, n_free)))
        elif name in spec.sums:
            if name in stack:
                raise SpecError(f"{key}.sums.{name}", f"sums form a cycle: {' -> '.join(stack + (name,))}")
            terms = [reference(t, f"{key}.sums.{name}[{j}]", stack + (name,)) for j, t in enumerate(spec.sums[name])]
            widths = {t.width for t in terms}
            if len(widths) != 1:
                raise SpecError(f"{key}.sums.{name}", f"terms have different widths {sorted(widths)}")
            sig = _Signal(terms[0].width, sum(t.Ly for t in terms), sum(t.Lw for t in terms))
        else:
            raise SpecError(where, f"unknown signal {name!r}")
        cache[name] = sig
        return sig

    def reference(text: str, where: str, stack: tuple[str, ...] = ()) -> _Signal:
        m = SIGNAL_REF.match(text)
        sig = signal(m["name"], where, stack)
        if m["a"] is not None:
            a = int(m["a"])
            b = int(m["b"]) if m["b"] is not None else a + 1
            if not (0 <= a < b <= sig.width):
                raise SpecError(where, f"{text!r} selects outside signal {m['name']!r} of width {sig.width}")
            sig = _Signal(b - a, sig.Ly[a:b], sig.Lw[a:b])
        if m["neg"]:
            sig = _Signal(sig.width, -sig.Ly, -sig.Lw)
        return sig

    def concat(refs: Sequence[str], where: str) -> _Signal:
        parts = [reference(r, f"{where}[{j}]" if len(refs) > 1 else where) for j, r in enumerate(refs)]
        return _Signal(sum(p.width for p in parts), np.vstack([p.Ly for p in parts]), np.vstack([p.Lw for p in parts]))

    # Block inputs U = F Y + H W.
    F_rows, H_rows = [], []
    for i, conn in enumerate(spec.blocks):
        sig = concat(conn.input, f"{key}.blocks[{i}].input")
        need = systems[conn.system].ninputs
        if sig.width != need:
            raise SpecError(
                f"{key}.blocks[{i}].input", f"system {conn.system!r} takes {need} input(s), the signal has {sig.width}"
            )
        F_rows.append(sig.Ly)
        H_rows.append(sig.Lw)
    F = np.vstack(F_rows)
    H = np.vstack(H_rows)

    A = _block_diag([np.asarray(s.A, float) for s in stacked])
    B = _block_diag([np.asarray(s.B, float) for s in stacked])
    C = _block_diag([np.asarray(s.C, float) for s in stacked])
    D = _block_diag([np.asarray(s.D, float) for s in stacked])
    R = _solve_feedthrough(F, D, np.hstack([F @ C, H]), key)
    n = A.shape[0]
    U_x, U_w = R[:, :n], R[:, n:]
    Y_x = C + D @ U_x
    Y_w = D @ U_w

    # Order inputs: uncertainty w first (block order), other exogenous, then control.
    exo_names = [_decl(t)[0] for t in spec.exogenous]
    ctrl_names = [_decl(t)[0] for t in spec.control]
    structure, perf = _structure(uncertainty, spec, exo_names, free, lambda r, w: reference(r, w).width, key)
    block_ws = [nm for b in uncertainty for nm in _names(b.w)]
    block_zs = [nm for b in uncertainty for nm in _names(b.z)]
    w_order = block_ws + [nm for nm in exo_names if nm not in block_ws]
    z_refs = block_zs + [e for e in spec.errors if e not in block_zs]

    in_cols, input_names = [], []
    for nm in w_order + ctrl_names:
        off, width = free[nm]
        in_cols.extend(range(off, off + width))
        input_names.extend([nm] if width == 1 else [f"{nm}[{k}]" for k in range(width)])
    out_refs = z_refs + list(spec.measurements)
    rows_y, rows_w, output_names = [], [], []
    for j, r in enumerate(out_refs):
        where = f"{key}.errors" if j < len(z_refs) else f"{key}.measurements"
        sig = reference(r, where)
        rows_y.append(sig.Ly)
        rows_w.append(sig.Lw)
        output_names.extend([r] if sig.width == 1 else [f"{r}[{k}]" for k in range(sig.width)])
    Gy = np.vstack(rows_y)
    Gw = np.vstack(rows_w)
    Cp = Gy @ Y_x
    Dp_all = Gy @ Y_w + Gw
    Bp = B @ U_w[:, in_cols] if n else np.zeros((0, len(in_cols)))
    P = state_space(A + B @ U_x, Bp, Cp, Dp_all[:, in_cols])

    n_u = sum(free[nm][1] for nm in ctrl_names)
    n_y = sum(reference(r, f"{key}.measurements").width for r in spec.measurements)
    return GeneralizedPlant(
        system=P,
        n_w=P.ninputs - n_u,
        n_u=n_u,
        n_z=P.noutputs - n_y,
        n_y=n_y,
        input_names=tuple(input_names),
        output_names=tuple(output_names),
        structure=structure,
        performance_blocks=perf,
    )


def _structure(uncertainty, spec, exo_names, free, width_of, key):
    """Block structure from the spec's uncertainty list, checked against the channels.

    With a structure, every exogenous input and every error must belong to
    exactly one block (declare the performance channels as a full complex
    block with ``performance: true``), so that mu of the closed loop is
    well defined.
    """
    if not uncertainty:
        return None, ()
    blocks, perf = [], []
    seen_w, seen_z = set(), set()
    for i, b in enumerate(uncertainty):
        ws, zs = _names(b.w), _names(b.z)
        for w in ws:
            if w not in exo_names:
                raise SpecError(f"uncertainty[{i}].w", f"{w!r} is not listed in {key}.exogenous")
        for z in zs:
            if z not in spec.errors:
                raise SpecError(f"uncertainty[{i}].z", f"{z!r} is not listed in {key}.errors")
        if seen_w.intersection(ws) or seen_z.intersection(zs) or len(set(ws)) < len(ws) or len(set(zs)) < len(zs):
            raise SpecError(f"uncertainty[{i}]", f"block {b.name!r} shares a channel with an earlier block")
        seen_w.update(ws)
        seen_z.update(zs)
        n_w = sum(free[w][1] for w in ws)
        n_z = sum(width_of(z, f"uncertainty[{i}].z") for z in zs)
        if b.kind != "complex_full" and n_w != n_z:
            raise SpecError(
                f"uncertainty[{i}].kind",
                f"a scalar block needs as many w as z entries; {b.w!r} has {n_w}, {b.z!r} has {n_z} (use complex_full)",
            )
        blocks.append(Block(b.name, b.kind, n_w, n_z))
        if b.performance:
            perf.append(i)
    missing_w = [nm for nm in exo_names if nm not in seen_w]
    missing_z = [e for e in spec.errors if e not in seen_z]
    if missing_w or missing_z:
        what = ", ".join(repr(x) for x in missing_w + missing_z)
        raise SpecError(
            "uncertainty",
            f"channels {what} belong to no block; every exogenous input and error needs one "
            "(declare the performance channels as a complex_full block with performance: true)",
        )
    return BlockStructure.of(blocks), tuple(perf)


def _names(signals: str | Sequence[str]) -> list[str]:
    """A block's ``w`` or ``z``: one signal name or a list of names (stacked in order)."""
    return [signals] if isinstance(signals, str) else list(signals)


def _solve_feedthrough(F: np.ndarray, D: np.ndarray, rhs: np.ndarray, key: str) -> np.ndarray:
    """``(I - F D)^-1 rhs``: the block inputs through the direct feedthrough, loops detected structurally.

    An algebraic loop is a cycle in the graph "block input i feeds block input j through a nonzero
    feedthrough"; it is read from the nonzero pattern of ``F D``, not from its numbers, so that gains of
    1e-6 and 1e6 in a chain (hand scaling) are never mistaken for a loop. Without a cycle ``N = F D`` is
    nilpotent and ``(I - N)^-1 = I + N + ... + N^(m-1)`` exactly, in topological order: no matrix is
    inverted at all. Only a structural loop goes through a linear solve, and is refused when ``I - F D``
    is singular relative to its own (row- and column-equilibrated) size.
    """
    N = F @ D
    m = N.shape[0]
    pattern = (np.abs(F) > 0).astype(float) @ (np.abs(D) > 0).astype(float) > 0
    order, remaining = [], set(range(m))  # input i depends on input j when pattern[i, j]
    deps = {i: set(np.flatnonzero(pattern[i])) for i in range(m)}
    while True:
        ready = [i for i in sorted(remaining) if not (deps[i] & remaining)]
        if not ready:
            break
        order.extend(ready)
        remaining.difference_update(ready)
    if not remaining:
        # forward substitution in dependency order: U_i = rhs_i + sum_j N_ij U_j over j already known
        U = np.zeros_like(rhs, dtype=float)
        for i in order:
            U[i] = rhs[i] + N[i] @ U
        return U
    loop = np.eye(m) - N
    # equilibrate before the conditioning test: units (metres against volts) must not look like a singular loop
    r = np.max(np.abs(loop), axis=1)
    c = np.max(np.abs(loop / np.where(r > 0, r, 1.0)[:, None]), axis=0)
    if not (np.all(r > 0) and np.all(c > 0)) or np.linalg.cond(loop / r[:, None] / c[None, :]) > 1e12:
        raise SpecError(
            f"{key}.sums",
            "the interconnection has an algebraic loop with no unique solution (I - F D singular) through block "
            f"inputs {sorted(int(i) for i in remaining)} (counted over all blocks' inputs, in block order)",
        )
    return np.linalg.solve(loop, rhs)


def _block_diag(mats: list[np.ndarray]) -> np.ndarray:
    rows = sum(m.shape[0] for m in mats)
    cols = sum(m.shape[1] for m in mats)
    out = np.zeros((rows, cols))
    r = c = 0
    for m in mats:
        out[r : r + m.shape[0], c : c + m.shape[1]] = m
        r += m.shape[0]
        c += m.shape[1]
    return out
