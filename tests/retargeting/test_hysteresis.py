"""Temporal hysteresis of hard contacts (retargeting.hysteresis, issue 10): a back contact
held on a backrest for a few frames and let go on its neighbours is dropped, a short gap in
a held run is bridged, and a part of a clip decides its frames as the whole clip does."""

import manipret
import numpy as np
import pytest
from manipret.retargeting import hysteresis as H
from manipret.retargeting import trunk

from tests.retargeting.test_trunk import BACK_FRONT, back_contacts, chair_scene

FPS = 30.0
#: Pelvis targets (m): one from which the chest reaches the backrest, one on the seat's front
#: edge from which it does not (the trunk would lie back 69°, see test_trunk).
NEAR, EDGE = [0.0, 0.54, -0.05], [0.0, 0.54, 0.21]


@pytest.fixture(scope="module")
def sk():
    return manipret.Skeleton.default(1.75)


def _backs(sk, reachable):
    pelvis = np.array([NEAR if r else EDGE for r in reachable], dtype=np.float64)
    chest = np.tile([0.0, 0.60, BACK_FRONT + 0.12], (len(reachable), 1))
    return back_contacts(sk, chair_scene(), pelvis, chest)


def test_runs_and_steady_on_known_masks():
    m = np.array([0, 1, 1, 0, 0, 1, 1, 1, 1, 0, 1], dtype=bool)
    assert H.runs(m) == [(1, 3), (5, 9), (10, 11)]
    assert H.steady(m, 3).astype(int).tolist() == [0, 0, 0, 0, 0, 1, 1, 1, 1, 0, 0]
    # The gap 3-4 (2 frames) is bridged, the one at 9 too; the run then spans 1-10.
    assert H.steady(m, 3, 2).astype(int).tolist() == [0] + [1] * 10
    no = np.ones_like(m)
    no[4] = False  # frame 4 cannot be bridged: the run 1-2 stays short and goes
    assert H.steady(m, 3, 2, no).astype(int).tolist() == [0, 0, 0, 0, 0] + [1] * 6
    # A gap at the clip's edge is not bounded: never filled.
    assert not H.steady(np.array([0, 1, 1, 1], dtype=bool), 1, 3)[0]


def test_a_part_decides_its_frames_as_the_whole_clip():
    rng = np.random.default_rng(7)
    mask = rng.random(400) < 0.6
    mask[100:160] = True
    whole = H.steady(mask, 8, 8)
    ctx = 20  # more than MIN_HOLD + MAX_GAP frames of context either side
    for start, end in [(0, 50), (37, 140), (150, 151), (300, 400)]:
        lo, hi = max(0, start - ctx), min(len(mask), end + ctx)
        part = H.steady(mask[lo:hi], 8, 8)[start - lo : end - lo]
        assert np.array_equal(part, whole[start:end]), (start, end)


def test_a_back_reached_on_a_few_frames_is_let_go(sk):
    # Reachable on 3 frames (0.1 s) between unreachable ones: the back flickered hard/soft.
    reach = [False] * 10 + [True] * 3 + [False] * 10
    src_pos, sc = _backs(sk, reach)
    trunk.hold_backs(sk, sc, src_pos, chair_scene())  # without fps: frame by frame
    assert sc.off_backrest is not None
    assert (~sc.off_backrest[:, 1]).sum() == 3
    src_pos, sc = _backs(sk, reach)
    trunk.hold_backs(sk, sc, src_pos, chair_scene(), FPS)
    assert sc.off_backrest is not None and sc.off_backrest[:, 1].all()
    assert not sc.off_backrest[:, 0].any()  # the pelvis is untouched


def test_a_short_gap_in_a_held_back_is_bridged_where_it_stays_reachable(sk):
    # Let go on a frame by the source side (off the source backrest there) while the pelvis
    # target stays put: the held points either side are reachable from it, so is the gap's
    # interpolated target.
    src_pos, sc = _backs(sk, [True] * 25)
    sc.off_backrest = np.zeros((25, 2), dtype=bool)
    sc.off_backrest[12, 1] = True
    trunk.hold_backs(sk, sc, src_pos, chair_scene(), FPS)
    assert sc.off_backrest is None or not sc.off_backrest[:, 1].any()
    assert np.allclose(sc.snapped[12, 1], sc.snapped[11, 1])
    # A gap where the trunk cannot reach the backrest (the pelvis on the seat's front edge)
    # is not bridged; neither is one longer than MAX_GAP: the back, lost and regained within
    # one source contact, is then not held on it at all (see the next test).
    src_pos, sc = _backs(sk, [True] * 12 + [False] + [True] * 12)
    trunk.hold_backs(sk, sc, src_pos, chair_scene(), FPS)
    assert sc.off_backrest is not None and sc.off_backrest[:, 1].all()
    gap = H.frames_of(H.MAX_GAP, FPS) + 1
    src_pos, sc = _backs(sk, [True] * (24 + gap))
    sc.off_backrest = np.zeros((24 + gap, 2), dtype=bool)
    sc.off_backrest[12 : 12 + gap, 1] = True
    trunk.hold_backs(sk, sc, src_pos, chair_scene(), FPS)
    assert sc.off_backrest is not None and sc.off_backrest[:, 1].all()


def test_a_back_lost_and_regained_within_one_contact_is_not_held_on_it(sk):
    """Held 12 frames, out of reach 3 (more than MAX_GAP), held 15: both runs are longer than
    MIN_HOLD, but the trunk would be pulled onto the backrest, let go and pulled on again
    while the source leans on it throughout; which frames pass the per-frame checks moved
    with 1-5 mm of the pelvis target (synth_writing: held 30-40, dropped at 41, jerk x3.17):
    let go there (MIN_HOLD either side of the gap; the rest, shorter than MIN_HOLD, goes
    too). Farther from the gap a long hold stays (a part of a clip decides as the whole
    clip), and a back out of reach only at the contact's end keeps its run."""
    src_pos, sc = _backs(sk, [True] * 12 + [False] * 3 + [True] * 15)
    trunk.hold_backs(sk, sc, src_pos, chair_scene(), FPS)
    assert sc.off_backrest is not None and sc.off_backrest[:, 1].all()
    hold = H.frames_of(H.MIN_HOLD, FPS)
    src_pos, sc = _backs(sk, [True] * 30 + [False] * 3 + [True] * 30)
    trunk.hold_backs(sk, sc, src_pos, chair_scene(), FPS)
    assert sc.off_backrest is not None
    off = sc.off_backrest[:, 1]
    assert off[30 - hold : 33 + hold].all()
    assert not off[: 30 - hold].any() and not off[33 + hold :].any()
    src_pos, sc = _backs(sk, [True] * 20 + [False] * 10)
    trunk.hold_backs(sk, sc, src_pos, chair_scene(), FPS)
    assert sc.off_backrest is not None
    assert not sc.off_backrest[:20, 1].any() and sc.off_backrest[20:, 1].all()


def test_the_probe_keeps_a_back_only_on_long_runs(sk):
    chest, hand = sk.roles["chest"], sk.roles["left_hand"]
    reach = [frozenset({hand, chest}) if 5 <= f < 8 or f >= 12 else frozenset({hand})
             for f in range(30)]  # fmt: skip
    out = H.steady_backs(sk, reach, FPS)
    assert all(hand in r for r in out)  # the hands are never let go
    assert [chest in r for r in out] == [f >= 12 for f in range(30)]
    pelvis = sk.roles["pelvis"]
    reach = [frozenset({pelvis}) if f != 3 else frozenset() for f in range(30)]
    assert [pelvis in r for r in H.steady_backs(sk, reach, FPS)] == [f >= 4 for f in range(30)]
