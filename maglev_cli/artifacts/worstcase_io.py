"""Store and read the worst-case analysis of a design (issue 15): ``designs/<d>/worst_case/<level>/``.

Layout (the README's "HDF5 layout" is the authority)::

    /designs/<d>/worst_case/<level>/   attrs margin_lower, margin_upper (fractions of the modelled uncertainty:
                                       1 = 100 %), destabilizing_omega, destabilizing_residual,
                                       destabilizing_pole_distance, nominal_gain, gain_lower, gain_upper,
                                       gain_omega, gain_upper_omega, notes, summary
        destabilizing                  compound, one row per uncertainty block: block, kind, value_real,
                                       value_imag, gain, parameter, parameter_value, percent_of_nominal, text
        worst                          the same columns: the perturbation of the worst-case gain's lower bound
"""

from __future__ import annotations

import h5py
import numpy as np

from maglev_cli.results import PerturbationEntry, WorstCaseResult

WORST_CASE = "worst_case"
DESTABILIZING = "destabilizing"
WORST = "worst"
NOTES = "notes"
SUMMARY = "summary"

_SCALARS = ("margin_lower", "margin_upper", "destabilizing_omega", "destabilizing_residual",
            "destabilizing_pole_distance", "nominal_gain", "gain_lower", "gain_upper", "gain_omega",
            "gain_upper_omega")
_ENTRY_FIELDS = [("block", "S64"), ("kind", "S16"), ("value_real", "f8"), ("value_imag", "f8"), ("gain", "f8"),
                 ("parameter", "S64"), ("parameter_value", "f8"), ("percent_of_nominal", "f8"), ("text", "S200")]


def _text(v) -> str:
    return v.decode() if isinstance(v, bytes) else str(v)


def _write_entries(group: h5py.Group, name: str, entries) -> None:
    rows = np.zeros(len(entries), dtype=_ENTRY_FIELDS)
    for i, e in enumerate(entries):
        rows[i] = tuple(getattr(e, k).encode()[:int(t[1:])] if t.startswith("S") else float(getattr(e, k))
                        for k, t in _ENTRY_FIELDS)
    group.create_dataset(name, data=rows)


def _read_entries(group: h5py.Group, name: str) -> tuple[PerturbationEntry, ...]:
    if name not in group:
        return ()
    return tuple(PerturbationEntry(**{k: (_text(r[k]) if t.startswith("S") else float(r[k])) for k, t in _ENTRY_FIELDS})
                 for r in np.atleast_1d(group[name][()]))


def write_worst_case(group: h5py.Group, w: WorstCaseResult, summary: str = "") -> None:
    """Store one level's worst-case analysis.

    Parameters
    ----------
    group : h5py.Group
        An empty group (``designs/<d>/worst_case/<level>``).
    w : WorstCaseResult
        The analysis.
    summary : str
        The result in plain words (:func:`maglev_cli.verification.worstcase.summary_line`).

    Returns
    -------
    None
    """
    for key in _SCALARS:
        group.attrs[key] = float(getattr(w, key))
    group.attrs[NOTES] = np.array(list(w.notes), dtype=h5py.string_dtype())
    group.attrs[SUMMARY] = summary
    _write_entries(group, DESTABILIZING, w.destabilizing)
    _write_entries(group, WORST, w.worst)


def read_worst_case(group: h5py.Group | None) -> dict[str, WorstCaseResult]:
    """Read ``designs/<d>/worst_case`` (one record per level; empty when absent).

    Parameters
    ----------
    group : h5py.Group or None
        The ``worst_case`` group of a design.

    Returns
    -------
    dict of str to WorstCaseResult
    """
    out = {}
    for level, sub in (group.items() if group is not None else ()):
        a = sub.attrs
        out[level] = WorstCaseResult(
            level=level, **{k: float(a[k]) for k in _SCALARS},
            destabilizing=_read_entries(sub, DESTABILIZING), worst=_read_entries(sub, WORST),
            notes=tuple(_text(n) for n in np.atleast_1d(a.get(NOTES, []))),
        )
    return out


def read_summaries(group: h5py.Group | None) -> dict[str, str]:
    """The stored plain-words summary per level (empty when absent).

    Parameters
    ----------
    group : h5py.Group or None
        The ``worst_case`` group of a design.

    Returns
    -------
    dict of str to str
    """
    return {level: _text(sub.attrs.get(SUMMARY, "")) for level, sub in (group.items() if group is not None else ())}
