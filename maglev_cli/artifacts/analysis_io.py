"""Store and read the analysis groups of issue 14: the generalized plant, margins and D scalings.

Layout (the README's "HDF5 layout" is the authority)::

    /generalized_plant/{A,B,C,D}     attrs input_names, output_names, n_w, n_u, n_z, n_y, performance_blocks
    /generalized_plant/blocks        compound: name, kind, n_w, n_z, performance (block order = channel order)
    /generalized_plant/weights/<name>/{A,B,C,D}
    /designs/<d>/margins/<level>/    loops (compound, one row per point and channel), simultaneous (compound,
                                     one row per point); attrs closed_loop_stable, closed_loop_max_real_pole
    /designs/<d>/iterations/<k>/dscales/   omega, data (n_blocks x F), fit (n_blocks x F); attr orders;
                                     D-G-K steps also g_fit (n_blocks x F, the realized G); attr g_orders

With ``/generalized_plant`` and a stored controller, mu of ``F_l(P, K)`` can be recomputed from the file
alone: ``M = P11 + P12 K (I - P22 K)^-1 P21`` (``u = K y``, y the last ``n_y`` outputs, u the last ``n_u``
inputs), its first ``blocks.n_z`` rows and ``blocks.n_w`` columns seen by the block structure.
"""

from __future__ import annotations

import control as ct
import h5py
import numpy as np

from maglev_cli.results import (DScalesRecord, GeneralizedPlantRecord, LoopMargins, MarginsResult,
                                SimultaneousDiskMargin)
from maglev_cli.systems import abcd, state_space
from maglev_cli.uncertainty import Block, BlockStructure

GENERALIZED_PLANT = "generalized_plant"
BLOCKS = "blocks"
WEIGHTS = "weights"
MARGINS = "margins"
LOOPS = "loops"
SIMULTANEOUS = "simultaneous"
DSCALES = "dscales"

_LOOP_FIELDS = [("point", "S8"), ("channel", "i4"), ("name", "S64"), ("gain_margin", "f8"),
                ("phase_crossover", "f8"), ("phase_margin", "f8"), ("gain_crossover", "f8"), ("disk_alpha", "f8"),
                ("disk_gain_low", "f8"), ("disk_gain_high", "f8"), ("disk_phase", "f8"), ("disk_omega", "f8")]
_SIM_FIELDS = [("point", "S8"), ("alpha_lower", "f8"), ("alpha_upper", "f8"), ("gain_low", "f8"),
               ("gain_high", "f8"), ("phase", "f8"), ("omega", "f8")]


def _str_attr(values) -> np.ndarray:
    return np.array([str(v) for v in values], dtype=h5py.string_dtype())


def _write_ss(group: h5py.Group, sys: ct.StateSpace) -> None:
    for name, m in zip("ABCD", abcd(sys)):
        group.create_dataset(name, data=np.asarray(m, dtype=np.float64))


def _read_ss(group: h5py.Group) -> ct.StateSpace:
    A, B, C, D = (np.atleast_2d(np.asarray(group[k][()], dtype=float)) for k in "ABCD")
    p, m = D.shape
    if not A.size:
        A, B, C = np.zeros((0, 0)), np.zeros((0, m)), np.zeros((p, 0))
    return state_space(A, B, C, D)


def _text(v) -> str:
    return v.decode() if isinstance(v, bytes) else str(v)


def write_generalized_plant(group: h5py.Group, gp: GeneralizedPlantRecord) -> None:
    """Store a generalized plant, its block structure and the weights.

    Parameters
    ----------
    group : h5py.Group
        An empty group (``/generalized_plant``).
    gp : GeneralizedPlantRecord
        The record.

    Returns
    -------
    None
    """
    _write_ss(group, gp.system)
    group.attrs["input_names"] = _str_attr(gp.input_names)
    group.attrs["output_names"] = _str_attr(gp.output_names)
    for key in ("n_w", "n_u", "n_z", "n_y"):
        group.attrs[key] = int(getattr(gp, key))
    group.attrs["performance_blocks"] = np.asarray(gp.performance_blocks, dtype=np.int64)
    if gp.structure is not None:
        rows = np.zeros(len(gp.structure.blocks), dtype=[("name", "S64"), ("kind", "S16"), ("n_w", "i4"),
                                                          ("n_z", "i4"), ("performance", "?")])
        for i, b in enumerate(gp.structure.blocks):
            rows[i] = (b.name.encode()[:64], b.kind.encode(), b.n_w, b.n_z, i in gp.performance_blocks)
        group.create_dataset(BLOCKS, data=rows)
    weights = group.create_group(WEIGHTS)
    for name, sys in gp.weights.items():
        _write_ss(weights.create_group(name), sys)


def read_generalized_plant(group: h5py.Group | None) -> GeneralizedPlantRecord | None:
    """Read ``/generalized_plant`` back into a record (None when the group is absent).

    Parameters
    ----------
    group : h5py.Group or None
        The stored group.

    Returns
    -------
    GeneralizedPlantRecord or None
    """
    if group is None:
        return None
    structure = None
    if BLOCKS in group:
        structure = BlockStructure.of([Block(_text(r["name"]), _text(r["kind"]), int(r["n_w"]), int(r["n_z"]))
                                       for r in np.atleast_1d(group[BLOCKS][()])])
    weights = {name: _read_ss(sub) for name, sub in group[WEIGHTS].items()} if WEIGHTS in group else {}
    a = group.attrs
    return GeneralizedPlantRecord(
        _read_ss(group), tuple(_text(n) for n in a["input_names"]), tuple(_text(n) for n in a["output_names"]),
        int(a["n_w"]), int(a["n_u"]), int(a["n_z"]), int(a["n_y"]), structure,
        tuple(int(i) for i in np.atleast_1d(a.get("performance_blocks", []))), weights)


def write_margins(group: h5py.Group, m: MarginsResult) -> None:
    """Store one level's margins (``designs/<d>/margins/<level>``).

    Parameters
    ----------
    group : h5py.Group
        An empty group.
    m : MarginsResult
        The margins.

    Returns
    -------
    None
    """
    group.attrs["closed_loop_stable"] = bool(m.closed_loop_stable)
    group.attrs["closed_loop_max_real_pole"] = float(m.closed_loop_max_real_pole)
    loops = np.zeros(len(m.loops), dtype=_LOOP_FIELDS)
    for i, lm in enumerate(m.loops):
        loops[i] = tuple(getattr(lm, k).encode()[:64] if t.startswith("S") else getattr(lm, k) for k, t in _LOOP_FIELDS)
    group.create_dataset(LOOPS, data=loops)
    sims = np.zeros(len(m.simultaneous), dtype=_SIM_FIELDS)
    for i, sm in enumerate(m.simultaneous):
        sims[i] = tuple(getattr(sm, k).encode() if t.startswith("S") else getattr(sm, k) for k, t in _SIM_FIELDS)
    group.create_dataset(SIMULTANEOUS, data=sims)


def _records(dataset, cls, fields):
    out = []
    for r in np.atleast_1d(dataset[()]):
        out.append(cls(**{k: (_text(r[k]) if t.startswith("S") else (int(r[k]) if t == "i4" else float(r[k])))
                          for k, t in fields}))
    return tuple(out)


def read_margins(group: h5py.Group | None) -> dict[str, MarginsResult]:
    """Read ``designs/<d>/margins`` (one entry per level; empty when absent).

    Parameters
    ----------
    group : h5py.Group or None
        The ``margins`` group of a design.

    Returns
    -------
    dict of str to MarginsResult
    """
    out = {}
    for level, sub in (group.items() if group is not None else ()):
        out[level] = MarginsResult(bool(sub.attrs["closed_loop_stable"]), float(sub.attrs["closed_loop_max_real_pole"]),
                                   _records(sub[LOOPS], LoopMargins, _LOOP_FIELDS),
                                   _records(sub[SIMULTANEOUS], SimultaneousDiskMargin, _SIM_FIELDS))
    return out


def write_dscales(group: h5py.Group, d: DScalesRecord) -> None:
    """Store an iteration's D scalings (``iterations/<k>/dscales``).

    Parameters
    ----------
    group : h5py.Group
        An empty group.
    d : DScalesRecord
        Data and fitted magnitudes.

    Returns
    -------
    None
    """
    group.create_dataset("omega", data=d.omega)
    group.create_dataset("data", data=d.data)
    group.create_dataset("fit", data=d.fit)
    group.attrs["orders"] = np.asarray(d.orders, dtype=np.int64)
    if d.g_fit is not None:  # D-G-K steps: the realized G (data is then the D data at that G)
        group.create_dataset("g_fit", data=d.g_fit)
        group.attrs["g_orders"] = np.asarray(d.g_orders, dtype=np.int64)


def read_dscales(group: h5py.Group | None) -> DScalesRecord | None:
    """Read ``iterations/<k>/dscales`` (None when absent).

    Parameters
    ----------
    group : h5py.Group or None
        The group.

    Returns
    -------
    DScalesRecord or None
    """
    if group is None:
        return None
    g_fit = np.atleast_2d(group["g_fit"][()]) if "g_fit" in group else None
    return DScalesRecord(np.asarray(group["omega"][()], dtype=float), np.atleast_2d(group["data"][()]),
                         np.atleast_2d(group["fit"][()]), tuple(int(o) for o in np.atleast_1d(group.attrs["orders"])),
                         g_fit, tuple(int(o) for o in np.atleast_1d(group.attrs.get("g_orders", []))))

