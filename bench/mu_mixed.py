"""Timing of ``mu_bounds`` on smooth frequency responses (issue 4's 2 s target).

Standalone: ``.venv/bin/python bench/mu_mixed.py [--freq 1000] [--repeats 3] [--profile CASE]``.

The test matrices are the frequency response of a random stable system with
5 inputs and 5 outputs (fixed seed, 10-20 states, poles spread over four
decades, some lightly damped), the kind of matrix a closed loop presents to
Delta.  Three cases, each on 1000 log-spaced frequencies:

- ``complex2``: the 2x2 corner with two complex scalar blocks;
- ``complex5``: 5x5 with five complex scalar blocks;
- ``ball``: 5x5 with the levitated-ball structure (15) of issue 4: three real
  scalars (delta_i, delta_x, delta_M), one complex scalar (Delta_i) and one
  complex scalar performance block (Delta_perf);
- ``ball_spec``: the real thing, the closed loop of ``specs/ball.yaml`` with the
  published controller (eq. 19) on 1e-3..1e5 rad/s, the grid of ``make bench`` stage 6
  (skipped if the spec does not build).

For each case it prints the best wall time of ``--repeats`` runs, the best
process CPU time (``time.process_time``) and its ratio to the CPU time of one
batched SVD of the same (F, n, n) stack (:func:`svd_reference`: the best of 20
calls of ``np.linalg.svd(M, compute_uv=False)``, and in brackets with the singular
vectors; issue 17's target for the ball is 50x), the peak upper and lower bounds, the relative gap at the peak (``MuBoundsResult.peak_gap``)
and the largest per-frequency gap.  ``--profile CASE`` runs cProfile once on
that case and prints the 25 most expensive functions (cumulative time).
``--seeds N`` adds the ball case for the systems of seeds 0..N-1 (time and gaps
per seed); ``--newton`` times the mixed bound's Newton descent (opt-in, see mu/upper.py).
``--floor CASE`` counts the LAPACK decompositions one ``mu_bounds`` call makes on that
case (rows per frequency, by routine and matrix shape) and times those decompositions
alone, batched over 1000 rows as numpy runs them, in units of one SVD per frequency
(:func:`lapack_floor`): the floor of the numpy path (54.5x on ``ball_spec``).  The compiled
path goes below it by replacing the descents' decompositions with its own small
eigendecomposition and the real-block search's batched calls with per-row code
(maglev_cli/mu/compiled_descent.py, compiled_tracking.py).
Timings on this shared 2-core machine vary with the load of other
processes by up to a factor of two: compare runs made at the same time.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import maglev_cli  # noqa: E402,F401  (first: it pins BLAS to one thread before numpy loads)

import numpy as np  # noqa: E402

from maglev_cli.mu.bounds import mu_bounds
from maglev_cli.uncertainty import Block, BlockStructure

SEED = 4


def random_stable_response(omega: np.ndarray, n_io: int = 5, seed: int = SEED) -> np.ndarray:
    """Frequency response ``C (j w I - A)^-1 B + D`` of a random stable system, shape (n_io, n_io, F).

    10-20 states (drawn from the seed): real poles and complex pairs with natural
    frequencies log-uniform in [0.1, 1000] rad/s and damping in [0.02, 0.7], in a
    random orthogonal basis; B, C, D Gaussian (D scaled by 0.1).  The response is
    normalized so that its largest singular value over the grid is 2, which puts
    the mu peak near 1 as in a closed loop close to robust stability.
    """
    rng = np.random.default_rng(seed)
    n = int(rng.integers(10, 21))
    n_pairs = n // 3
    A = np.zeros((n, n))
    k = 0
    for _ in range(n_pairs):
        wn = 10 ** rng.uniform(-1, 3)
        zeta = rng.uniform(0.02, 0.7)
        A[k:k + 2, k:k + 2] = [[-zeta * wn, wn * np.sqrt(1 - zeta**2)], [-wn * np.sqrt(1 - zeta**2), -zeta * wn]]
        k += 2
    for i in range(k, n):
        A[i, i] = -(10 ** rng.uniform(-1, 3))
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    A = Q @ A @ Q.T
    B = rng.standard_normal((n, n_io)) * np.sqrt(np.abs(np.diag(A)))[:, None]
    C = rng.standard_normal((n_io, n))
    D = 0.1 * rng.standard_normal((n_io, n_io))
    s = 1j * np.asarray(omega)
    X = np.linalg.solve(s[:, None, None] * np.eye(n) - A, np.broadcast_to(B, (s.size, n, n_io)))
    H = C @ X + D  # (F, n_io, n_io)
    H *= 2.0 / np.linalg.norm(H, ord=2, axis=(1, 2)).max()
    return np.moveaxis(H, 0, -1)


def _best_cpu(f, repeats: int = 20) -> float:
    """Best process CPU time of ``repeats`` calls of ``f()``."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.process_time()
        f()
        best = min(best, time.process_time() - t0)
    return best


def svd_reference(M: np.ndarray, repeats: int = 20) -> tuple[float, float]:
    """Best process CPU time of one batched SVD of the stack ``M`` (n, n, F) over frequency.

    Returns ``(singular values only, with the singular vectors)`` in seconds: the unit
    of issue 17's "within 50x of one SVD per frequency".
    """
    stack = np.ascontiguousarray(np.moveaxis(M, -1, 0))
    return (_best_cpu(lambda: np.linalg.svd(stack, compute_uv=False), repeats),
            _best_cpu(lambda: np.linalg.svd(stack, full_matrices=False), repeats))


# the numpy.linalg routines counted by lapack_floor
_DECOMPOSITIONS = ("svd", "eigh", "eigvalsh", "eig", "eigvals", "inv", "solve")


def lapack_floor(M: np.ndarray, st, omega: np.ndarray) -> list[tuple[str, tuple, float, float]]:
    """The decompositions of one ``mu_bounds(M, st)`` call and their cost alone.

    Every call of the routines in ``_DECOMPOSITIONS`` is counted (on the numpy path, with
    the compiled code switched off) by routine, matrix
    shape and, for the SVD, whether singular vectors are computed, weighted by its
    number of matrices (the batch size).  Each kind is then timed on a batch of 1000
    random matrices of its shape (Hermitian positive definite for ``eigh`` and
    ``eigvalsh``) and the per-matrix time multiplied by its count.

    Returns
    -------
    list of (routine, shape, rows per frequency, CPU time in units of one SVD per frequency)
        Largest cost first.  The sum is the time the bounds would take if nothing but
        these decompositions cost anything.
    """
    counts: dict[tuple, int] = {}
    originals = {name: getattr(np.linalg, name) for name in _DECOMPOSITIONS}

    def counting(name):
        def call(a, *args, **kw):
            arr = np.asarray(a)
            key = (name, arr.shape[-2:], kw.get("compute_uv", True) if name == "svd" else None)
            counts[key] = counts.get(key, 0) + int(np.prod(arr.shape[:-2], dtype=int))
            return originals[name](a, *args, **kw)
        return call

    from maglev_cli.mu import upper

    compiled = upper._COMPILED
    try:
        # the compiled mixed descent's eigendecompositions are not numpy calls: count the
        # numpy descent's, which are the same (one eigh per objective row, same algorithm)
        upper._COMPILED = False
        for name in _DECOMPOSITIONS:
            setattr(np.linalg, name, counting(name))
        mu_bounds(M, st, omega=omega)
    finally:
        upper._COMPILED = compiled
        for name, f in originals.items():
            setattr(np.linalg, name, f)
    n_freq = M.shape[-1]
    unit = svd_reference(M)[0]
    rng = np.random.default_rng(0)
    rows = []
    for (name, shape, uv), n in counts.items():
        X = rng.standard_normal((1000, *shape)) + 1j * rng.standard_normal((1000, *shape))
        if name in ("eigh", "eigvalsh"):
            X = np.conj(np.swapaxes(X, 1, 2)) @ X
        f = originals[name]
        if name == "solve":
            cost = _best_cpu(lambda: f(X, X[:, :, :1]))
        elif name == "svd":
            cost = _best_cpu(lambda: f(X, compute_uv=uv))
        else:
            cost = _best_cpu(lambda: f(X))
        label = f"{name}{'' if uv is None else (' (U, V)' if uv else ' (values)')}"
        rows.append((label, tuple(shape), n / n_freq, cost / 1000 * n / unit))
    return sorted(rows, key=lambda r: -r[3])


def timed_bounds(M, st, omega, repeats):
    """``mu_bounds`` ``repeats`` times: (best wall time, best CPU time, the last result)."""
    walls, cpus = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        res = mu_bounds(M, st, omega=omega)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return min(walls), min(cpus), res


def cases(n_freq: int) -> dict[str, tuple[np.ndarray, np.ndarray, BlockStructure]]:
    """The three benchmark problems: name -> (omega, M_omega, structure)."""
    omega = np.logspace(-2, 4, n_freq)
    M5 = random_stable_response(omega)
    ball = BlockStructure.of([
        Block("delta_i", "real_scalar"), Block("delta_x", "real_scalar"), Block("delta_M", "real_scalar"),
        Block("Delta_i", "complex_scalar"), Block("Delta_perf", "complex_scalar"),
    ])
    return {
        "complex2": (omega, M5[:2, :2].copy(), BlockStructure.of([Block(f"c{i}", "complex_scalar") for i in range(2)])),
        "complex5": (omega, M5, BlockStructure.of([Block(f"c{i}", "complex_scalar") for i in range(5)])),
        "ball": (omega, M5, ball),
    }


def ball_spec_case(omega: np.ndarray):
    """(omega, M, structure) of specs/ball.yaml closed with the published controller."""
    from maglev_cli.model.build import build_generalized_plant, build_plant
    from maglev_cli.model.plants import ball
    from maglev_cli.spec import parse_spec
    from maglev_cli.systems import frequency_response, lower_lft

    spec = parse_spec((Path(__file__).resolve().parents[1] / "specs" / "ball.yaml").read_text())
    gp = build_generalized_plant(spec, build_plant(spec))
    cl = lower_lft(gp.system, ball.published_controller(), 1, 1)
    return omega, frequency_response(cl, omega)[: gp.structure.n_z, : gp.structure.n_w], gp.structure


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--freq", type=int, default=1000, help="number of frequencies")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per case (best is reported)")
    names = ["complex2", "complex5", "ball", "ball_spec"]
    ap.add_argument("--profile", choices=names, help="cProfile one case")
    ap.add_argument("--case", action="append", choices=names, help="only these cases")
    ap.add_argument("--seeds", type=int, default=0, help="also run the ball case for seeds 0..N-1")
    ap.add_argument("--floor", choices=names, help="count and time the LAPACK decompositions of one case")
    ap.add_argument("--newton", action="store_true",
                    help="the mixed bound by the Newton descent (mu/upper.py _USE_NEWTON, off by default)")
    args = ap.parse_args(argv)
    if args.newton:
        from maglev_cli.mu import upper

        upper._USE_NEWTON = True
    probs = cases(args.freq)
    try:
        # the grid of bench/run.py's stage 6 (stage_ball_mu), so the two report the same ratio
        probs["ball_spec"] = ball_spec_case(np.logspace(-3, 5, args.freq))
    except Exception as exc:  # the spec belongs to another module: report, do not fail the timing
        print(f"ball_spec skipped: {type(exc).__name__}: {exc}")
    if args.floor:
        omega, M, st = probs[args.floor]
        table = lapack_floor(M, st, omega)
        print(f"{'decomposition':<18s} {'shape':>8s} {'per freq':>9s} {'x SVD':>7s}")
        for label, shape, per_freq, cost in table:
            print(f"{label:<18s} {'x'.join(map(str, shape)):>8s} {per_freq:9.1f} {cost:7.1f}")
        print(f"{'all':<18s} {'':>8s} {sum(r[2] for r in table):9.1f} {sum(r[3] for r in table):7.1f}")
        return 0
    if args.profile:
        omega, M, st = probs[args.profile]
        prof = cProfile.Profile()
        prof.runcall(mu_bounds, M, st, omega=omega)
        pstats.Stats(prof).sort_stats("cumulative").print_stats(25)
        return 0
    print(f"{'case':<10s} {'wall [s]':>9s} {'CPU [s]':>8s} {'x SVD (with U, V)':>18s} {'peak upper':>11s} "
          f"{'peak lower':>11s} {'peak gap':>9s} {'max gap':>8s}")
    for name in args.case or list(probs):
        omega, M, st = probs[name]
        wall, cpu, res = timed_bounds(M, st, omega, args.repeats)
        s_only, s_uv = svd_reference(M)
        ratio = f"{cpu / s_only:7.0f} ({cpu / s_uv:4.0f})"
        print(f"{name:<10s} {wall:9.3f} {cpu:8.3f} {ratio:>18s} {res.peak_upper:11.5f} {res.peak_lower:11.5f} "
              f"{100 * res.peak_gap:8.2f}% {100 * res.gap.max():7.2f}%")
    omega, _, st = probs["ball"]
    for seed in range(args.seeds):
        M = random_stable_response(omega, seed=seed)
        wall, cpu, res = timed_bounds(M, st, omega, args.repeats)
        s_only, s_uv = svd_reference(M)
        ratio = f"{cpu / s_only:7.0f} ({cpu / s_uv:4.0f})"
        print(f"{'ball s=' + str(seed):<10s} {wall:9.3f} {cpu:8.3f} {ratio:>18s} {res.peak_upper:11.5f} "
              f"{res.peak_lower:11.5f} {100 * res.peak_gap:8.2f}% {100 * res.gap.max():7.2f}%")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
