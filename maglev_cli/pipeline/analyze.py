"""``maglev analyze``: mu analysis of controllers from a spec or a stored result."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Callable

import numpy as np

from maglev_cli import artifacts
from maglev_cli.artifacts import layout
from maglev_cli.verification.robustness import loop_shaping_controller, verify_controller
from maglev_cli.errors import MaglevError, SpecError
from maglev_cli.model.build import build_generalized_plant, build_plant
from maglev_cli.pipeline.design import analyze_reference, grid_settings
from maglev_cli.results import RunResult
from maglev_cli.verification.sampled import verify_discrete
from maglev_cli.spec import LMI_METHODS, LOOP_SHAPING_METHODS, load_spec, parse_spec
from maglev_cli.synthesis.lmi.check import robust_performance_check
from maglev_cli.synthesis.lmi.design import uncertainty_structure, verification_from_check
from maglev_cli.systems import lower_lft, sample_time
from maglev_cli.pipeline.summary import verification_row


def analyze_source(
    source: str | Path, controller: str | None, progress: Callable[[str], None], out_dir: str | Path = "results"
) -> tuple[list[dict], Path | None]:
    """Analyse the controllers of ``source`` (spec or result file).

    A result file gets its ``verification`` groups replaced in place (through a
    temporary copy); a spec's references are written to
    ``<out_dir>/<name>/<name>-analysis.h5``. Result files are read only
    through :mod:`maglev_cli.artifacts` (records of :mod:`maglev_cli.artifacts.read`).

    Parameters
    ----------
    source : str or pathlib.Path
        A spec (YAML) or a result file (``.h5``, ``.hdf5``).
    controller : str, optional
        Only this controller: a reference name for a spec, a controller key
        (``<design>/<level>``, ``references/<name>``, ``references/<name>/discrete``) for a result file.
    progress : callable
        Receives one progress line at a time.
    out_dir : str or pathlib.Path
        Output folder for a spec's analysis file.

    Returns
    -------
    rows : list of dict
        Summary rows for the terminal table.
    stored : Path or None
        The file that was written.
    """
    source = Path(source)
    if source.suffix.lower() in (".h5", ".hdf5"):
        return _analyze_result(source, controller, progress)
    spec, text = load_spec(source)
    names = list(spec.references)
    if controller is not None:
        if controller not in spec.references:
            raise SpecError("--controller", f"no reference {controller!r} in the spec; it has {', '.join(names) or 'none'}")
        names = [controller]
    if not names:
        raise SpecError("references", "the spec lists no references to analyse (analyze a result file for designs)")
    plant = build_plant(spec)
    gp = build_generalized_plant(spec, plant)
    refs = []
    for name in names:
        progress(f"[analyze] {name} ...")
        refs.append(analyze_reference(spec, name, gp))
    run = RunResult(spec.name, text, plant.system, plant.input_names, plant.output_names, references=tuple(refs))
    path = artifacts.write_run(Path(out_dir) / spec.name / f"{spec.name}-analysis.h5", run)
    rows = []
    for r in refs:
        rows.append(verification_row(r.name, r.verification))
        if r.reduced_verification is not None:
            rows.append(verification_row(f"{r.name} (reduced, {r.reduced.nstates} states)", r.reduced_verification))
        if r.discrete_verification is not None:
            rows.append(verification_row(f"{r.name} (discrete, {r.discrete_attrs['dt'] * 1e6:.4g} us)", r.discrete_verification))
    return rows, path


def _analyze_result(path: Path, controller: str | None, progress) -> tuple[list[dict], Path]:
    result = artifacts.read_result(path, require=True)
    spec = parse_spec(result.spec_yaml, str(path))
    plant = build_plant(spec)
    stored_A = result.plant.A
    if stored_A.shape != np.asarray(plant.system.A).shape or not np.allclose(stored_A, plant.system.A):
        raise SpecError("", f"{path}: the stored plant differs from the one its stored spec builds (different maglev version?)")
    if spec.interconnection is None or not spec.uncertainty and not plant.real_blocks:
        raise SpecError(
            "interconnection",
            f"{path}: its spec has no interconnection with an uncertainty structure, which mu analysis needs "
            "(without one, loop-shaping designs are checked by their recomputed closed-loop norm, stored with the design)",
        )
    controllers = {key: stored.to_state_space() for key, stored in result.controllers().items()}
    # Loop-shaping controllers (u = K (r - y), or K [r; y]) enter the generalized plant through their
    # feedback part, as the pipeline verifies them (verification.robustness.loop_shaping_controller).
    shaped = [k for k in controllers if not layout.is_reference_key(k) and layout.split_key(k)[0] in spec.designs
              and spec.designs[layout.split_key(k)[0]].method in LOOP_SHAPING_METHODS]
    for k in shaped:
        method = spec.designs[layout.split_key(k)[0]].method
        gp_k = build_generalized_plant(spec, plant, _design_with_overrides(k, spec))
        try:
            controllers[k] = loop_shaping_controller(gp_k, plant.system, controllers[k], method == "loop_shaping_2dof")
        except MaglevError as exc:
            progress(f"[analyze] {k}: a loop-shaping controller the generalized plant cannot take ({exc}); skipped")
            controllers.pop(k)
    if controller is not None:
        if controller not in controllers:
            raise SpecError("--controller", f"no controller {controller!r} in {path}; it has {', '.join(controllers)}")
        controllers = {controller: controllers[controller]}
    rows, results = [], {}
    for key, K in controllers.items():
        gp = build_generalized_plant(spec, plant, _design_with_overrides(key, spec))
        progress(f"[analyze] {key} ...")
        if sample_time(K) is not None:
            # Sampled-data check: plant and weights by zero-order hold, mu on the unit circle.
            v = verify_discrete(gp, K, grid_settings(spec.analysis))
        elif _lmi_design(key, spec):
            v = _lmi_verification(result.design(layout.split_key(key)[0]).gamma, key, spec, gp, K)
        else:
            v = verify_controller(gp, K, layout.split_key(key)[1], **grid_settings(spec.analysis))
        results[key] = v
        rows.append(verification_row(key, v))
    artifacts.store_verifications(path, results)
    return rows, path


def _design_with_overrides(key: str, spec) -> str | None:
    """The design whose own ``systems`` (or ``r``) define the plant of controller ``key`` (None: the shared plant)."""
    if layout.is_reference_key(key):
        return None
    design = layout.split_key(key)[0]
    if design not in spec.designs:
        return None
    d = spec.designs[design]
    return design if d.systems or getattr(d, "r", None) is not None else None


def _lmi_design(key: str, spec) -> bool:
    if layout.is_reference_key(key):
        return False
    design = layout.split_key(key)[0]
    return design in spec.designs and spec.designs[design].method in LMI_METHODS


def _lmi_verification(gamma: float, key: str, spec, gp, K):
    """An LMI design is re-checked as the pipeline checks it: delta grid and RP mixed mu at its stored gamma."""
    design, level = layout.split_key(key)
    structure = uncertainty_structure(design, gp)
    check = robust_performance_check(lower_lft(gp.system, K, gp.n_y, gp.n_u), structure, gamma,
                                     n_grid=spec.designs[design].check_grid)
    v = verification_from_check(gp, structure, K, check)
    return v if level == "full" else replace(v, level=level)
