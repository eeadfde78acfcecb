"""Time to refusal of the command line's usage errors (issue 11, defect 9): each exits 2 up
front, within 30 s, not after the work. Timings live here, not in the pass/fail tests; the
cases are tests/test_cli_safety.py's ``USAGE_ERRORS``, run the way that test runs them.

    python -m pytest benches/bench_cli_refusal.py -s
"""

from __future__ import annotations

import importlib.util
import time
from pathlib import Path

import pytest

_SPEC = importlib.util.spec_from_file_location(
    "cli_safety_cases", Path(__file__).parents[1] / "tests" / "test_cli_safety.py"
)
assert _SPEC is not None and _SPEC.loader is not None
S = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(S)


@pytest.mark.parametrize("args, fragment", S.USAGE_ERRORS)
def test_usage_errors_are_refused_up_front(tmp_path, args, fragment):
    t0 = time.perf_counter()
    r = S.cli(*args, cwd=tmp_path)
    seconds = time.perf_counter() - t0
    print(f"\n{' '.join(args)[:60]!r}: exit {r.returncode} in {seconds:.2f} s")
    assert r.returncode == 2 and fragment in r.stderr, r.stderr
    assert seconds < 30  # refused up front, not after the work
