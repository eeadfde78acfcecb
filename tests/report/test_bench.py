"""`manipret bench`: the table's rows are measured (never filled in), peers are checked
against the core before they are timed, and absent peers are named."""

from __future__ import annotations

import manipret as mp
import numpy as np
import pytest
from manipret.report import bench


def test_crowd_rows_are_measured_and_name_every_quality_miss(monkeypatch):
    from manipret.report import crowd_bench

    rows = crowd_bench.crowd_table(quick=True)
    assert [r.figure.split(", ")[-1] for r in rows] == [
        "1 thread", "2 threads", "quality goals", "1 thread", "vs the reference pipeline"
    ]  # fmt: skip
    # The reference pipeline is timed beside the core on the same job, and is slower.
    assert rows[3].figure.startswith("reference pipeline (NumPy twins)")
    for r in rows[3:]:
        assert float(r.manipret.split()[0].replace(",", "")) > 0
        assert float(r.ratio.rstrip("x").replace(",", "")) > 1
    assert "labels equal" in rows[3].how
    for r in rows[:2]:
        assert float(r.manipret.split()[0].replace(",", "")) > 0
    assert float(rows[1].ratio.rstrip("x")) > 0
    ok, total = rows[2].manipret.split()[0].split("/")
    assert total == "2" and 0 <= int(ok) <= 2
    # Each member that misses a goal is named in the row, with the goal.
    assert (rows[2].how == "every goal met") == (ok == "2")
    table = bench.format_table(rows + [crowd_bench.long_clip_row()])
    assert len({len(line) for line in table.splitlines()}) == 1  # aligned columns


def test_crowd_quality_names_the_failing_goal():
    from types import SimpleNamespace

    from manipret.report import crowd_bench

    class Rep:
        def __init__(self, depth):
            self.depth = depth

        def goals(self):
            return {
                "penetration_depth": {"value": self.depth, "passed": self.depth <= 0.01},
                "jerk": {"value": None, "passed": None},
            }

    people = [SimpleNamespace(name="p00", height=1.5), SimpleNamespace(name="p01", height=1.9)]
    results = [SimpleNamespace(report=Rep(0.002)), SimpleNamespace(report=Rep(0.025))]
    ok, misses = crowd_bench._quality(people, results)
    assert ok == 1 and misses == "penetration_depth: p01 (worst 0.025)"


def test_ray_rows_time_a_checked_peer():
    pytest.importorskip("embreex")
    office = mp.bundled_scene("office")
    peers, _ = bench._peers(office)
    o, d = bench._cone_rays(office, 20, seed=0)
    assert len(o) == 20 * 256
    rows = bench._ray_rows("cone", office, o, d, 4.0, 1, {"embreex": peers["embreex"]})
    assert len(rows) == 1 and rows[0].peer.startswith("embreex ")
    assert float(rows[0].ratio.rstrip("x")) > 0


def test_a_disagreeing_peer_is_refused():
    hit = np.array([True, True, False])
    with pytest.raises(RuntimeError, match="disagrees"):
        bench._check_peer("x", hit, np.array([0, -1, -1]), np.array([1.0, np.inf, np.inf]),
                          np.array([1.0, 2.0, np.inf]))  # fmt: skip
    with pytest.raises(RuntimeError, match="disagrees"):
        bench._check_peer("x", hit, np.array([0, 0, -1]), np.array([1.0, 2.1, np.inf]),
                          np.array([1.0, 2.0, np.inf]))  # fmt: skip


def test_absent_peers_are_named(monkeypatch):
    def missing(scene):
        raise ImportError("no open3d")

    monkeypatch.setattr(bench, "_Open3d", missing)
    _, absent = bench._peers(mp.bundled_scene("office"))
    assert "Open3D" in absent


def test_only_measures_one_group_of_rows():
    rows = bench.run_bench(quick=True, only="FK")
    assert [r.figure.split(",")[0] for r in rows] == ["FK", "FK"]
