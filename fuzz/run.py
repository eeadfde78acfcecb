"""Run one harness under atheris (libFuzzer): ``python3 -m fuzz.run TARGET STATS.json -- ARGS``.

Before fuzzing, every reader is warmed up on its seeds (imports, the Rust thread pool, the
shipped models), then the address space is capped at what the process then uses plus
:data:`ALLOCATION_LIMIT`: an input that makes manipret allocate more than that fails with a
MemoryError, which the harness does not catch, so atheris reports it as a crash.
"""

from __future__ import annotations

import resource
import sys
from pathlib import Path

import atheris

#: The largest allocation (bytes) a fuzz input may cause: 1 GiB.
ALLOCATION_LIMIT = 2**30


def _vm_bytes() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmSize in /proc/self/status")


def main() -> None:
    target, stats_path = sys.argv[1], sys.argv[2]
    rest = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
    with atheris.instrument_imports(include=["manipret"]):
        import manipret  # noqa: F401
        import manipret.cli  # noqa: F401
        import manipret.io.scenefile  # noqa: F401
    from fuzz import harness

    seeds = Path(__file__).parent / "corpus" / target
    for p in sorted(seeds.glob("*")):  # warm up: lazy imports, thread pool, caches
        try:
            harness.TARGETS[target](p.read_bytes())
        except Exception:  # noqa: BLE001 - a failing seed shows up again in the run itself
            pass
    limit = _vm_bytes() + ALLOCATION_LIMIT
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    harness.STATS.__init__()  # count only the fuzzed inputs

    def one(data: bytes) -> None:
        try:
            harness.run_one(target, data)
        finally:  # every input: libFuzzer ends the process with exit(), no Python clean-up
            harness.STATS.save(stats_path)

    atheris.Setup([sys.argv[0], *rest], one)
    try:
        atheris.Fuzz()
    finally:
        harness.STATS.save(stats_path)


if __name__ == "__main__":
    main()
