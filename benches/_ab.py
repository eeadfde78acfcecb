"""Two builds side by side (shared by ``ab_crowd.py`` and ``ab_fk.py``): each build is a
worker process running a script with that build's ``python`` directory as ``PYTHONPATH``,
which prints ``ready`` and then one JSON line of timings per ``go`` line on its stdin."""

import json
import os
import subprocess
import sys


def worker(py: str, script: str, args: list[str]) -> subprocess.Popen:
    """Start ``script`` (Python source) with ``args`` on build ``py``; wait for its ``ready``."""
    env = dict(os.environ, PYTHONPATH=py)
    p = subprocess.Popen(
        [sys.executable, "-c", script, *args],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert p.stdout.readline().strip() == "ready"
    return p


def interleaved(ws: dict[str, subprocess.Popen], rounds: int) -> dict[str, list[dict]]:
    """Per worker (``"old"``, ``"new"``), its timings of each round, the order alternating
    round by round; the workers are closed at the end."""
    res: dict[str, list[dict]] = {k: [] for k in ws}
    for r in range(rounds):
        for name in ("old", "new") if r % 2 == 0 else ("new", "old"):
            w = ws[name]
            w.stdin.write("go\n")
            w.stdin.flush()
            res[name].append(json.loads(w.stdout.readline()))
    for w in ws.values():
        w.stdin.close()
        w.wait()
    return res
