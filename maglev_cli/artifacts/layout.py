"""Names of the result-file layout: the one place that knows where things are stored.

The layout itself is documented in the README ("HDF5 layout"), which is the
authority; this module spells it out for :mod:`.write` and :mod:`.read`::

    /                         attrs spec_name, spec_sha256, maglev_version, created_utc, time_<stage>_s
    /spec_yaml
    /plant/nominal/{A,B,C,D}  attrs input_names, output_names
    /designs/<d>/             attrs method, gamma, the design's own
        iterations/<k>/       attrs; controller/{A,B,C,D}; omega, mu_upper, mu_lower
        controller/{full,reduced,discrete}/{A,B,C,D}
        verification/<level>/ attrs; omega, mu_upper, mu_lower, sigma_max, ...
        simulation/<case>/    t, y, u (sampled/{t,y,u}); attrs
        <study>/              arrays as datasets, scalars as attrs (disturbance)
        verdict/              entries (compound: requirement, level, case, metric, value, limit, passed, ...); attrs passed, n_failed
        worst_case/<level>/   attrs margin_lower/upper, gain_lower/upper, ...; destabilizing, worst (artifacts/worstcase_io.py)
    /references/<r>/controller/{A,B,C,D}, discrete/{A,B,C,D}, verification/{full,discrete}/
    /sweeps/<s>/table, effects

Controllers are named by *keys* (what ``maglev analyze --controller`` takes):
``<design>/<level>`` for a design, ``references/<r>`` for a published
controller and ``references/<r>/discrete`` for its discretized version.
"""

from __future__ import annotations

# ----------------------------------------------------------------- root
SPEC_NAME = "spec_name"
SPEC_SHA256 = "spec_sha256"
MAGLEV_VERSION = "maglev_version"
CREATED_UTC = "created_utc"
#: Root attribute: the id of the run that wrote the file (the report's ``maglev-run-id`` meta tag matches it).
RUN_ID = "run_id"
#: Group of the designs that failed: ``failures/<design>`` with attributes ``message``.
FAILURES = "failures"
FAILURE_MESSAGE = "message"


def failure_path(design: str) -> str:
    """Group recording a failed design.

    Parameters
    ----------
    design : str
        Design name.

    Returns
    -------
    str
        ``failures/<design>``.
    """
    return f"{FAILURES}/{design}"
SPEC_YAML = "spec_yaml"
PLANT = "plant"
PLANT_NOMINAL = "plant/nominal"
INPUT_NAMES = "input_names"
OUTPUT_NAMES = "output_names"
DESIGNS = "designs"
REFERENCES = "references"
SWEEPS = "sweeps"

# ----------------------------------------------------------------- state-space groups
MATRICES = ("A", "B", "C", "D")
DT = "dt"  # attr of a discrete system

# ----------------------------------------------------------------- inside a design or reference
METHOD = "method"
GAMMA = "gamma"
SCALINGS = "scalings"  # dk_iteration designs: "d" (D-K) or "dg" (D-G-K)
MESSAGES = "messages"
DESCRIPTION = "description"
ITERATIONS = "iterations"
CONTROLLER = "controller"
VERIFICATION = "verification"
SIMULATION = "simulation"
SAMPLED = "sampled"  # simulation/<case>/sampled/{t,y,u}
REFERENCE_DISCRETE = "discrete"  # references/<r>/discrete/{A,B,C,D}
REFERENCE_REDUCED = "reduced"  # references/<r>/reduced/{A,B,C,D} (a reference with reduce:), attrs method, hsv, ...
LEVELS = ("full", "reduced", "discrete")  # controller and verification levels of a design
STUDY_GROUPS = ("disturbance", "monte_carlo")  # designs/<d>/<study>: arrays as datasets, scalars as attributes
VERDICT = "verdict"  # designs/<d>/verdict/: dataset entries (one row per requirement check); attrs passed, n_failed
VERDICT_ENTRIES = "entries"
VERDICT_TEXT_COLUMNS = ("requirement", "level", "case", "metric", "relation", "note")  # string columns of entries
VERDICT_NUMBER_COLUMNS = ("value", "limit")
VERDICT_PASSED = "passed"  # column of entries, and attr of the verdict group (every check passed)
VERDICT_N_FAILED = "n_failed"

# ----------------------------------------------------------------- verification groups
OMEGA = "omega"
MU_UPPER = "mu_upper"
MU_LOWER = "mu_lower"
SIGMA_MAX = "sigma_max"
OPTIONAL_CURVES = ("rs_upper", "rs_lower", "np_sigma")
MU_UPPER_COMPLEX = "mu_upper_complex"

# ----------------------------------------------------------------- sweeps
TABLE = "table"
EFFECTS = "effects"

REFERENCE_KEY_PREFIX = f"{REFERENCES}/"
"""Controller keys of published controllers start with this."""


def design_path(design: str) -> str:
    """Group of a design.

    Parameters
    ----------
    design : str
        Design name (an identifier).

    Returns
    -------
    str
        ``designs/<design>``.
    """
    return f"{DESIGNS}/{design}"


def verdict_path(design: str) -> str:
    """Group of a design's verdict (its requirement checks).

    Parameters
    ----------
    design : str
        Design name.

    Returns
    -------
    str
        ``designs/<design>/verdict``.
    """
    return f"{design_path(design)}/{VERDICT}"


def iteration_path(design: str, k: int) -> str:
    """Group of D-K iteration ``k`` (1, 2, ...) of a design.

    Parameters
    ----------
    design : str
        Design name.
    k : int
        Iteration number, from 1.

    Returns
    -------
    str
        ``designs/<design>/iterations/<k>``.
    """
    return f"{design_path(design)}/{ITERATIONS}/{k}"


def controller_path(design: str, level: str) -> str:
    """State-space group of a design's controller at ``level``.

    Parameters
    ----------
    design : str
        Design name.
    level : str
        ``full``, ``reduced`` or ``discrete``.

    Returns
    -------
    str
        ``designs/<design>/controller/<level>``.
    """
    return f"{design_path(design)}/{CONTROLLER}/{level}"


def verification_path(design: str, level: str) -> str:
    """Verification group of a design's controller at ``level``.

    Parameters
    ----------
    design : str
        Design name.
    level : str
        ``full``, ``reduced`` or ``discrete``.

    Returns
    -------
    str
        ``designs/<design>/verification/<level>``.
    """
    return f"{design_path(design)}/{VERIFICATION}/{level}"


def simulation_path(design: str, case: str) -> str:
    """Group of one simulated case of a design.

    Parameters
    ----------
    design : str
        Design name.
    case : str
        ``<level>_<case>`` as the pipeline names it.

    Returns
    -------
    str
        ``designs/<design>/simulation/<case>``.
    """
    return f"{design_path(design)}/{SIMULATION}/{case}"


def reference_path(reference: str) -> str:
    """Group of a published controller.

    Parameters
    ----------
    reference : str
        Reference name.

    Returns
    -------
    str
        ``references/<reference>``.
    """
    return f"{REFERENCES}/{reference}"


def reference_controller_path(reference: str, discrete: bool = False) -> str:
    """State-space group of a published controller (or of its discretized version).

    Parameters
    ----------
    reference : str
        Reference name.
    discrete : bool
        The discretized controller instead of the published one.

    Returns
    -------
    str
        ``references/<reference>/controller`` or ``references/<reference>/discrete``.
    """
    return f"{reference_path(reference)}/{REFERENCE_DISCRETE if discrete else CONTROLLER}"


def reference_verification_path(reference: str, level: str = "full") -> str:
    """Verification group of a published controller.

    Parameters
    ----------
    reference : str
        Reference name.
    level : str
        ``full`` (the published controller) or ``discrete``.

    Returns
    -------
    str
        ``references/<reference>/verification/<level>``.
    """
    return f"{reference_path(reference)}/{VERIFICATION}/{level}"


def sweep_path(sweep: str) -> str:
    """Group of a parameter sweep.

    Parameters
    ----------
    sweep : str
        Sweep name.

    Returns
    -------
    str
        ``sweeps/<sweep>``.
    """
    return f"{SWEEPS}/{sweep}"


def design_controller_key(design: str, level: str) -> str:
    """Key of a design's controller at ``level``.

    Parameters
    ----------
    design : str
        Design name.
    level : str
        ``full``, ``reduced`` or ``discrete``.

    Returns
    -------
    str
        ``<design>/<level>``.
    """
    return f"{design}/{level}"


def reference_controller_key(reference: str, discrete: bool = False) -> str:
    """Key of a published controller (or of its discretized version).

    Parameters
    ----------
    reference : str
        Reference name.
    discrete : bool
        The discretized controller.

    Returns
    -------
    str
        ``references/<reference>`` or ``references/<reference>/discrete``.
    """
    return f"{REFERENCE_KEY_PREFIX}{reference}" + (f"/{REFERENCE_DISCRETE}" if discrete else "")


def is_reference_key(key: str) -> bool:
    """Whether a controller key names a published controller.

    Parameters
    ----------
    key : str
        Controller key.

    Returns
    -------
    bool
        True for ``references/...`` keys.
    """
    return key.startswith(REFERENCE_KEY_PREFIX)


def split_key(key: str) -> tuple[str, str]:
    """Owner name and level of a controller key.

    Parameters
    ----------
    key : str
        ``<design>/<level>``, ``references/<r>`` or ``references/<r>/discrete``.

    Returns
    -------
    name : str
        The design or reference name.
    level : str
        The level: a design's level; ``full`` or ``discrete`` for a reference.

    Raises
    ------
    ValueError
        If the key has neither form.
    """
    parts = key.split("/")
    if is_reference_key(key) and len(parts) in (2, 3) and (len(parts) == 2 or parts[2] == REFERENCE_DISCRETE):
        return parts[1], REFERENCE_DISCRETE if len(parts) == 3 else "full"
    if not is_reference_key(key) and len(parts) == 2 and all(parts):
        return parts[0], parts[1]
    raise ValueError(f"{key!r} is not a controller key (<design>/<level>, references/<name>[/discrete])")


def key_verification_path(key: str) -> str:
    """Verification group of the controller named by ``key``.

    Parameters
    ----------
    key : str
        Controller key (see :func:`split_key`).

    Returns
    -------
    str
        ``designs/<d>/verification/<level>`` or ``references/<r>/verification/<full|discrete>``.
    """
    name, level = split_key(key)
    return reference_verification_path(name, level) if is_reference_key(key) else verification_path(name, level)
