"""dkpy on the beam problem, run in a child process with a hard timeout.

dkpy (https://pypi.org/project/dkpy/) is the Python D-K iteration package we
compare against. Its structured singular value routine solves one cvxpy LMI
bisection per frequency (Clarabel), parallelized over frequencies with
joblib, and its D-K loop has no time bound of its own. We therefore run it in
a separate process that starts its own process group (so joblib's worker
processes belong to it) and kill that group by id when the time is up.

The workers return plain numpy arrays (picklable) and an error text instead
of raising, so the parent can print what failed.

Configuration used (dkpy 0.1.x API, read from its installed source):

- ``DkIterFixedOrder(HinfSynSlicot(), SsvLmiBisection(n_jobs=...),
  DScaleFitSlicot(), n_iterations=N, fit_order=1)``: dkpy's default synthesis
  (python-control ``hinfsyn``, SLICOT SB10AD with its own gamma search), its
  default mu upper bound, SLICOT SB10YD first-order D fits. ``n_iterations``
  counts D fits, so dkpy does ``N + 1`` K steps.
- ``n_jobs``: dkpy's default (-1) spreads frequencies over all cores with
  joblib; the bench passes 1 unless told otherwise, because maglev uses one
  core and, on this shared 2-core machine, -1 was not faster (23.6 s with one
  process, 25.1 s with -1, 41 s with 2, for 200 frequencies).
- Block structure: two ``ComplexFullBlock(1, 1)`` (a 1x1 full complex block is
  a complex scalar), the last one normalized to D = 1 by dkpy.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
import traceback
import warnings

import maglev_cli  # noqa: F401  (first: it pins BLAS to one thread before numpy loads)
import numpy as np


def _has_none(mu) -> bool:
    """dkpy marks a frequency where its bisection failed with None."""
    return mu is None or any(m is None for m in mu)


def _block_structure(n_blocks: int = 2):
    """``n_blocks`` 1x1 complex blocks (dkpy has no real blocks: real ones are treated as complex)."""
    import dkpy

    return [dkpy.ComplexFullBlock(1, 1) for _ in range(n_blocks)]


def _dk_worker(conn, abcd, n_y, n_u, omega, n_iterations, fit_order, n_jobs):
    """D-K iteration with dkpy; sends a dict of results (or an error text) on ``conn``."""
    os.setpgrp()  # our own process group: joblib workers join it and die with it
    out: dict = {"error": None, "k_steps": [], "ssv_steps": []}
    try:
        import control as ct
        import dkpy

        warnings.filterwarnings("ignore", module="cvxpy")

        class TimedSynthesis(dkpy.HinfSynSlicot):
            """dkpy's default K step, with each call's gamma and time recorded."""

            def synthesize(self, P, n_y, n_u):
                t0 = time.perf_counter()
                K, N, gamma, info = super().synthesize(P, n_y, n_u)
                out["k_steps"].append(
                    {
                        "time_s": time.perf_counter() - t0,
                        "gamma": None if gamma is None else float(gamma),
                        "plant_order": int(P.nstates),
                        "K_order": None if K is None else int(K.nstates),
                        "K": None if K is None else tuple(np.asarray(x, float) for x in (K.A, K.B, K.C, K.D)),
                    }
                )
                return K, N, gamma, info

        class TimedSsv(dkpy.SsvLmiBisection):
            """dkpy's default mu upper bound, with each call's peak and time recorded."""

            def compute_ssv(self, N_omega, block_structure=None):
                t0 = time.perf_counter()
                res = super().compute_ssv(N_omega, block_structure)
                mu = res[0]
                out["ssv_steps"].append(
                    {
                        "time_s": time.perf_counter() - t0,
                        "n_freq": int(N_omega.shape[2]),
                        "mu_peak": None if _has_none(mu) else float(np.max(mu)),
                    }
                )
                return res

        P = ct.ss(*abcd)
        dk = dkpy.DkIterFixedOrder(
            controller_synthesis=TimedSynthesis(),
            structured_singular_value=TimedSsv(n_jobs=n_jobs),
            d_scale_fit=dkpy.DScaleFitSlicot(),
            n_iterations=n_iterations,
            fit_order=fit_order,
        )
        t0 = time.perf_counter()
        K, N, mu, fit_info, info = dk.synthesize(P, n_y, n_u, omega, _block_structure())
        out["time_s"] = time.perf_counter() - t0
        out["dkpy_version"] = getattr(dkpy, "__version__", None)
        if K is None:
            out["error"] = "dkpy returned no controller (hinfsyn raised a SlycotError on a scaled plant)"
        else:
            out["K"] = tuple(np.asarray(x, float) for x in (K.A, K.B, K.C, K.D))
            out["mu_peak_own_grid"] = float(mu)
    except BaseException:  # report anything, the parent decides
        out["error"] = traceback.format_exc(limit=6)
    conn.send(out)
    conn.close()


def _ssv_worker(conn, M_omega, n_jobs):
    """dkpy's complex mu upper bound on given matrices; sends mu and time."""
    os.setpgrp()
    out: dict = {"error": None}
    try:
        import dkpy

        warnings.filterwarnings("ignore", module="cvxpy")
        ssv = dkpy.SsvLmiBisection(n_jobs=n_jobs)
        t0 = time.perf_counter()
        mu, _, _, info = ssv.compute_ssv(M_omega, _block_structure(M_omega.shape[0]))
        out["time_s"] = time.perf_counter() - t0
        if _has_none(mu):
            out["error"] = f"SsvLmiBisection failed at some frequency: {info.get('status')}"
        out["mu"] = None if mu is None else np.array([np.nan if m is None else m for m in mu], dtype=float)
    except BaseException:
        out["error"] = traceback.format_exc(limit=6)
    conn.send(out)
    conn.close()


def _run_child(target, args, timeout_s: float) -> dict:
    """Run ``target(conn, *args)`` in a spawned process; kill its process group after ``timeout_s``."""
    ctx = mp.get_context("spawn")
    parent_conn, child_conn = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=target, args=(child_conn, *args), daemon=False)
    t0 = time.perf_counter()
    proc.start()
    child_conn.close()
    result: dict
    if parent_conn.poll(timeout_s):
        try:
            result = parent_conn.recv()
        except EOFError:
            result = {"error": f"child process died without a result (exit code {proc.exitcode})"}
        proc.join(timeout=10)  # it has sent its result and is exiting
    else:
        result = {"error": f"timed out after {timeout_s:.0f} s (killed); raise the timeout or lower iterations/grid"}
    # Whatever is left in the child's group (joblib workers, or the child on a timeout)
    # was started by this benchmark: end it by group id.
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    proc.join(timeout=5)
    result["child_wall_s"] = time.perf_counter() - t0
    return result


def run_dkpy_dk(system, n_y, n_u, omega, n_iterations=2, fit_order=1, n_jobs=1, timeout_s=300.0) -> dict:
    """dkpy D-K on ``system`` (python-control StateSpace, inputs [w; u], outputs [z; y])."""
    abcd = tuple(np.asarray(x, float) for x in (system.A, system.B, system.C, system.D))
    return _run_child(
        _dk_worker, (abcd, n_y, n_u, np.asarray(omega, float), n_iterations, fit_order, n_jobs), timeout_s
    )


def run_dkpy_ssv(M_omega, n_jobs=1, timeout_s=240.0) -> dict:
    """dkpy's complex mu upper bound (``SsvLmiBisection``) on an (n_z, n_w, F) stack."""
    return _run_child(_ssv_worker, (np.asarray(M_omega, complex), n_jobs), timeout_s)
