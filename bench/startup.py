"""How fast a bad spec is refused: every listed bad-spec case through the real CLI (one process each).

Issue 11 asks that every invalid spec is refused in under 1 s, issue 17 that a
spec with an unknown key is refused in under 0.5 s. The cases are the
bad-spec table of ``tests/test_hardening.py`` (one source of truth) plus a
misspelt top-level key; each runs ``maglev design CASE.yaml`` in a new process
(the start-up is part of the cost) and is timed by wall clock and by the
child's CPU time (user + system: what the run costs without the other load on a
shared machine).

Run: ``.venv/bin/python bench/startup.py`` (``make bench`` runs it too).
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.test_hardening import CASES, _write_case  # noqa: E402


def _unknown_key(text: str) -> str:
    return text + "\nzz_misspelt_key: 1\n"


def run_one(path: Path, out: Path) -> tuple[int, float, float, str]:
    """(exit code, wall s, child CPU s, first line of stderr) of one CLI run."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([str(ROOT / ".venv" / "bin" / "maglev"), "design", str(path), "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    line = (proc.stderr.strip().splitlines() or [""])[0]
    return proc.returncode, wall, cpu, line


def main(argv: list[str] | None = None) -> int:
    """Run the cases and print one line each, then the worst times.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (``--only-exit-2``).

    Returns
    -------
    int
        0 when every case exited as listed.
    """
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.2f} (wall times include the others' load; CPU is the run's own)")
    rows, ok = [], True
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cases = [("unknown top-level key", "beam", ("text", "beam", _unknown_key), 2)]
        cases += [(c[0], c[1], c[2], c[3]) for c in CASES]
        for i, (name, spec, mutator, code) in enumerate(cases):
            case_dir = tmp / f"c{i}"
            case_dir.mkdir()
            path = _write_case(case_dir, spec, mutator)
            rc, wall, cpu, line = run_one(path, case_dir / "out")
            ok &= rc == code
            rows.append((name, rc, wall, cpu))
            print(f"  {name:34s} exit {rc} (want {code})  wall {wall:5.2f} s  cpu {cpu:5.2f} s  {line[:70]}")
    bad = [r for r in rows if r[1] == 2]
    worst_wall = max(bad, key=lambda r: r[2])
    worst_cpu = max(bad, key=lambda r: r[3])
    print(f"\n{len(bad)} refused specs: worst wall {worst_wall[2]:.2f} s ({worst_wall[0]}), "
          f"worst cpu {worst_cpu[3]:.2f} s ({worst_cpu[0]}); unknown key: wall {rows[0][2]:.2f} s, "
          f"cpu {rows[0][3]:.2f} s (targets: every refusal < 1 s, unknown key < 0.5 s)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
