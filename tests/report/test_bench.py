"""`manipret bench`: the table's rows are measured (never filled in), peers are checked
against the core before they are timed, and absent peers are named."""

from __future__ import annotations

import manipret as mp
import numpy as np
import pytest
from manipret.report import bench


def test_pending_rows_say_not_measured():
    rows = bench.pending_rows()
    assert rows and all(r.manipret == bench.NOT_MEASURED for r in rows)
    table = bench.format_table(rows)
    assert table.count("not measured yet") == len(rows)
    assert len({len(line) for line in table.splitlines()}) == 1  # aligned columns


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
