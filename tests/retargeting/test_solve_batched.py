"""The whole-motion solve's start, every frame's prioritised IK batched into one call per kind
of frame, is the per-frame loop's bit for bit: poses and the eased targets it leaves."""

import copy
import importlib
from pathlib import Path

import manipret
import numpy as np
from manipret.retargeting.crowd import retarget_many
from manipret.scene.scene import bundled_scene
from manipret.scene.workplace import workplace_of
from manipret.synth.poses import participants, synthesize_clip

solve_mod = importlib.import_module("manipret.retargeting.solve")


def _loop(sk, frame_targets, frame_refs, easing, opt, keep):
    """The per-frame loop of solve_motion (warm_start="reference", no push-out)."""
    n = len(frame_targets)
    out_rot = np.zeros((n, len(sk), 4), np.float32)
    out_root = np.zeros((n, 3), np.float32)
    for f, ((targets, prio), (r_rot, r_root)) in enumerate(
        zip(frame_targets, frame_refs, strict=True)
    ):
        rot, root = solve_mod._solve_frame(
            sk, targets, prio, r_rot, r_root, (r_rot, r_root), None, opt, keep=keep, push=False
        )
        if easing[f]:
            free = sk.forward(rot, root)
            for role, e in easing[f].items():
                name = sk.roles[role]
                targets[name] = e.target(free[sk.index(name)])
                prio[name] = e.priority
            rot, root = solve_mod._solve_frame(
                sk, targets, prio, r_rot, r_root, (rot, root), None, opt, keep=keep, push=False
            )
        out_rot[f], out_root[f] = rot, root
    return out_rot, out_root


def _clip():
    """(office, drafting, a 40-frame typing + leaning-back clip at the office desk)."""
    office, drafting = bundled_scene("office"), bundled_scene("drafting")
    person = participants(1, seed=4)[0]
    motion = synthesize_clip(
        ["typing", "leaning_back"], workplace_of(office), person, frames=40, fps=30.0, seed=10
    )[0]
    return office, drafting, motion


def test_batched_frames_equal_the_per_frame_loop(monkeypatch):
    office, drafting, motion = _clip()
    real = solve_mod._solve_frames_batched
    seen = {"calls": 0, "eased": 0}

    def checked(sk, frame_targets, frame_refs, easing, opt, keep, memo=None):
        a_ft, b_ft = copy.deepcopy(frame_targets), copy.deepcopy(frame_targets)
        want = _loop(sk, a_ft, frame_refs, easing, opt, keep)
        got = real(sk, b_ft, frame_refs, easing, opt, keep)
        for w, g in zip(want, got, strict=True):
            assert w.dtype == g.dtype
            np.testing.assert_array_equal(w, g)
        for (ta, pa), (tb, pb) in zip(a_ft, b_ft, strict=True):
            assert list(ta) == list(tb) and pa == pb
            for k in ta:
                np.testing.assert_array_equal(np.asarray(ta[k]), np.asarray(tb[k]))
        seen["calls"] += 1
        seen["eased"] += sum(bool(e) for e in easing)
        return real(sk, frame_targets, frame_refs, easing, opt, keep, memo)

    monkeypatch.setattr(solve_mod, "_solve_frames_batched", checked)
    clf, gen = manipret.ManipulationClassifier.default(), manipret.ReferencePoseGenerator.default()
    retarget_many([(motion, office, drafting)], threads=1, classifier=clf, generator=gen)
    assert seen["calls"] >= 1 and seen["eased"] > 0  # eased frames were solved twice


def test_kept_joints_see_every_block_of_a_long_clip():
    """``kept_joints`` tests a long clip a block of frames at a time (no float64 copy of the
    whole clip): a role-less joint turned, or a clavicle moved off the identity, only in the
    clip's last frames is not kept; left still, both are."""
    from manipret.io.bvh import load_bvh

    sk = load_bvh(Path(__file__).parents[1] / "data" / "cmu_names.bvh").skeleton
    n = 2 * solve_mod._KEPT_BLOCK + 7
    still = sk.rest_rotations(n).astype(np.float32)
    assert {"LHipJoint", "LeftShoulder"} <= set(solve_mod.kept_joints(sk, still))
    moved = still.copy()
    turn = np.array([np.sin(0.05), 0.0, 0.0, np.cos(0.05)], np.float32)
    moved[-3:, sk.index("LHipJoint")] = turn
    moved[-3:, sk.index("LeftShoulder")] = turn
    kept = set(solve_mod.kept_joints(sk, moved))
    assert "LHipJoint" not in kept and "LeftShoulder" not in kept


def test_memo_gives_the_fresh_solve_of_every_frame(monkeypatch):
    """With a memo filled by an earlier call, a call whose frames' targets partly moved (leg
    room's solves) gives the bits and eased targets of a call without it, and solves only the
    frames whose inputs changed."""
    office, drafting, motion = _clip()
    real = solve_mod._solve_frames_batched
    seen = {"checked": 0}
    memo: dict = {}

    def checked(sk, frame_targets, frame_refs, easing, opt, keep, memo_arg=None):
        first = copy.deepcopy(frame_targets)
        real(sk, first, frame_refs, easing, opt, keep, memo)  # fills the memo
        moved = copy.deepcopy(frame_targets)
        name = next(k for k in moved[0][0])
        shifted = [f for f in range(0, len(moved), 3) if name in moved[f][0]]
        for f in shifted:  # every third frame's first target moves 2 cm
            moved[f][0][name] = np.asarray(moved[f][0][name], np.float64) + 0.02
        a_ft, b_ft = copy.deepcopy(moved), copy.deepcopy(moved)
        want = real(sk, a_ft, frame_refs, easing, opt, keep)
        calls, known = [], len(memo)
        monkeypatch.setattr(solve_mod, "solve_ik", lambda *a, **k: calls.append(1) or ik(*a, **k))
        got = real(sk, b_ft, frame_refs, easing, opt, keep, memo)
        monkeypatch.setattr(solve_mod, "solve_ik", ik)
        for w, g in zip(want, got, strict=True):
            np.testing.assert_array_equal(w, g)
        for (ta, pa), (tb, pb) in zip(a_ft, b_ft, strict=True):
            assert list(ta) == list(tb) and pa == pb
            for k in ta:
                np.testing.assert_array_equal(np.asarray(ta[k]), np.asarray(tb[k]))
        assert calls  # the moved frames were solved again ...
        assert len(memo) - known == len(shifted) > 0  # ... and only they were added
        seen["checked"] += 1
        return real(sk, frame_targets, frame_refs, easing, opt, keep, memo_arg)

    ik = solve_mod.solve_ik
    monkeypatch.setattr(solve_mod, "_solve_frames_batched", checked)
    clf, gen = manipret.ManipulationClassifier.default(), manipret.ReferencePoseGenerator.default()
    retarget_many([(motion, office, drafting)], threads=1, classifier=clf, generator=gen)
    assert seen["checked"] >= 1
