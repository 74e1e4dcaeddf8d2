"""Shared fixtures: the beam spec and its generalized plant."""

from __future__ import annotations

from pathlib import Path

import pytest

# Before any test module imports numpy: the package's single-threaded BLAS setting (maglev_cli/__init__.py)
# must be in the environment when numpy loads OpenBLAS, or the suite runs with one BLAS thread per core
# (small matrices, 2 cores shared with the test's own work: the order-160 H-infinity tests took 45 s wall
# instead of 7 s).
import maglev_cli  # noqa: E402,F401

ROOT = Path(__file__).resolve().parents[1]
BEAM_SPEC = ROOT / "specs" / "beam.yaml"


@pytest.fixture(scope="session")
def beam_spec():
    from maglev_cli.spec import load_spec

    return load_spec(BEAM_SPEC)


@pytest.fixture(scope="session")
def beam_gp(beam_spec):
    from maglev_cli.model.build import build_generalized_plant, build_plant

    spec, _ = beam_spec
    return build_generalized_plant(spec, build_plant(spec))
