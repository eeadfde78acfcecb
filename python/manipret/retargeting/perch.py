"""The perch: a seated pelvis on a seat much higher than the source's is brought up to a
line near the seat's front rim, so that the thighs slope down from the hip joints to the feet
on the floor clear of the seat, as people sit on bar stools (issue 10)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from manipret.body.capsules import bone_segments, capsule_samples
from manipret.body.skeleton import Skeleton
from manipret.constants import DEFAULT_HEIGHT, UP
from manipret.report.volume import trusted_signed_distance
from manipret.retargeting.contacts import SourceContacts
from manipret.retargeting.legs import LEGS, capsule_depths
from manipret.retargeting.options import RetargetOptions
from manipret.retargeting.parts import distance_to_part
from manipret.retargeting.timing import smooth_rows
from manipret.scene.scene import Scene

__all__ = ["perch_slide", "apply_perch", "PERCH_PROBES"]

#: Frames of the whole clip, on an even grid, from which the perch's slide is found: a
#: part of a long clip (a chunk) finds the same slide as the whole clip.
PERCH_PROBES = 64
#: How far (m, for a 1.75 m body) inside its seat region's edges the perch keeps a seated
#: pelvis: the pelvis sits on the seat, not past its front edge (synth_leaning_back: the
#: stacking chair's perch slid the pelvis 1.3 cm past the edge, where nothing is under it).
PERCH_EDGE_MARGIN = 0.03
#: Width (m) of the rounded corner where a seated pelvis meets the perch line
#: (:func:`_perch_blend`): the pelvis's forward motion flattens onto the line smoothly.
PERCH_BLEND = 0.02
#: A leg whose capsules overlap the furniture by no more than this (m) clears it for the
#: perch (the penetration goal allows 1 cm on 1 % of frames; a hip joint 4-5 cm above the
#: seat already has its 5 cm thigh capsule touching it).
PERCH_CLEAR = 0.005
#: A frame needs the perch only where sliding gets its legs at least this much (m) less deep
#: in the seat: 75_18's swivel stool gained 1 cm from a 2 cm slide, which moved the seated
#: feet's pins and put the thighs through the counter on 18 more standing frames; 75_17's
#: foot under the bar stool keeps its shin in the foot rail however far the pelvis slides
#: (4.4 to 3.0 cm at 30 cm).
PERCH_GAIN = 0.02
#: Spacing (m) of the samples of the body above the legs that a perch's slide may not push
#: into the table (:func:`_body_room`; coarser than the metric's, for speed).
PERCH_BODY_SPACING = 0.05
#: The body segments (:data:`~manipret.body.capsules.CAPSULE_RADII` keys) that a perch's
#: slide may not push into the table: the trunk and head (the arms of a manipulating frame
#: follow their targets, not the reference; the legs are the leg model's).
PERCH_TRUNK = ("pelvis", "spine", "chest", "neck", "head")


def perch_slide(
    sk: Skeleton,
    probe: SourceContacts,
    ref_rot: NDArray,
    moved: NDArray,
    pin_h: NDArray,
    forward: NDArray,
    floor: float,
    target: Scene,
    opt: RetargetOptions,
) -> NDArray:
    """A seat much higher than the source's: the *perch line* ``(4,)`` float64 — the
    horizontal unit direction toward the seat's front ``[:3]`` and how far along it (m,
    world coordinate ``p · dir``) ``[3]`` — that every seated pelvis target behind it is
    brought up to, so that the thighs, from the hip joints down to the feet on the floor,
    slope down clear of the seat's front rim (the metric's capsules, not bone axes); zeros
    when no frame needs it. Found on probe frames of the whole clip (:data:`PERCH_PROBES` of
    them, evenly spaced): ``probe`` their source contacts, ``ref_rot (n, J, 4)`` their
    turned source rotations, ``moved (n, J, 3)`` transferred joints, ``pin_h (n, J)``
    landing heights. The line is where the frames that need the most slide get their legs
    clear (:func:`_perch_needs`), never past where a frame behind it may go (on the seat,
    its distance to the seat part within 5 mm of what it was)."""
    kp = probe.index("pelvis")
    if kp < 0 or opt.perch <= 0:
        return np.zeros(4)
    seated = probe.seated()
    tgt_seat = probe.part_map.get(int(probe.part[seated, kp][0])) if seated.any() else None
    if tgt_seat is None:
        return np.zeros(4)
    fwd = np.asarray(forward, dtype=np.float64) * np.array([1.0, 0.0, 1.0])
    fwd /= np.linalg.norm(fwd)
    pelvis = probe.snapped[seated, kp]
    need, bound = _perch_needs(
        sk, ref_rot[seated], pelvis, moved[seated], pin_h[seated],
        floor, target, tgt_seat, fwd, opt.perch,
    )  # fmt: skip
    bound[_on_backrest(probe)[seated]] = 0.0  # a back on a backrest stays there
    line = _perch_line(pelvis @ fwd, need, bound)
    return np.zeros(4) if line is None else np.concatenate([fwd, [line]])


def _on_backrest(sc: SourceContacts) -> NDArray:
    """(F,) bool: frames whose chest or spine touches a target backrest (a support contact
    measured against the part: sliding the pelvis forward takes the back off it;
    synth_at_pedestal_desk's leaning back missed it by 2.5 cm)."""
    lean = np.zeros(len(sc.near), dtype=bool)
    if sc.target_backrests:
        for k, r in enumerate(sc.roles):
            if r in ("chest", "spine"):
                lean |= sc.near[:, k] & np.isin(sc.part[:, k], list(sc.backrests))
    return lean


def _perch_line(u: NDArray, need: NDArray, bound: NDArray) -> float | None:
    """The perch line (m along the forward direction) of frames at ``u (n,)`` that need
    ``need (n,)`` m of slide and may slide ``bound (n,)`` m at most: the farthest that a
    frame needing a slide must reach, lowered until every frame behind it can reach it.
    None when no frame needs a slide or the line moves none of those that do."""
    if not np.any(need > 0):
        return None
    line = float(np.max((u + need)[need > 0]))
    for _ in range(len(u)):
        behind = u < line
        reach = float(np.min((u + bound)[behind])) if behind.any() else line
        if reach >= line - 1e-9:
            break
        line = reach
    return line if line > float(np.min(u[need > 0])) + 1e-9 else None


def apply_perch(
    line: NDArray,
    sc: SourceContacts,
    ref_root: NDArray,
    opt: RetargetOptions,
    fps: float,
    target: Scene,
) -> NDArray:
    """Bring the seated pelvis up to the perch ``line`` (:func:`perch_slide`): each seated
    frame's contact target in ``sc.snapped`` and reference root in ``ref_root (F, 3)`` slides
    forward to the line where it is behind it, with a smooth corner
    (:data:`PERCH_BLEND` wide) so that the pelvis's forward motion stays smooth, and rises or
    falls with the seat of ``target`` as in :func:`_perch_needs`; frames ahead of it stay. In
    place, ramped in and out of seated runs (the nearest seated frame's slide and rise,
    Gaussian weights) so that the pelvis never jumps. Returns the slide of every frame,
    ``(F,)`` m along the line's direction."""
    kp = sc.index("pelvis")
    n = len(ref_root)
    if kp < 0 or not np.any(line) or n == 0:
        return np.zeros(n)
    fwd, at = np.asarray(line[:3], dtype=np.float64), float(line[3])
    seated = sc.seated()
    if not seated.any():
        return np.zeros(n)
    u = sc.snapped[:, kp] @ fwd
    slide = _perch_blend(u, at, PERCH_BLEND) - u
    idx, frames = np.flatnonzero(seated), np.arange(n)
    after = np.searchsorted(idx, frames)  # the first seated frame at or after each frame
    right = idx[np.minimum(after, len(idx) - 1)]
    left = idx[np.maximum(after - 1, 0)]
    nearest = np.where(np.abs(left - frames) < np.abs(right - frames), left, right)
    sig = max(1.0, 0.5 * opt.transition * fps)
    ramp = smooth_rows(seated.astype(np.float64), np.arange(n), sig)
    w = np.minimum(1.0, 2.0 * ramp[:, 0])
    w[seated] = 1.0
    rise = _followed_rise(sc, kp, seated, slide * seated, fwd, target)
    s = w * slide[nearest]
    move = s[:, None] * fwd + (w * rise[nearest])[:, None] * UP
    sc.snapped[:, kp] += move
    ref_root += move
    return s


def _followed_rise(
    sc: SourceContacts, kp: int, seated: NDArray, slide: NDArray, fwd: NDArray, target: Scene
) -> NDArray:
    """(F,) m: how far each seated pelvis target slid by ``slide (F,)`` m along ``fwd (3,)``
    rises to keep its distance to the seat of ``target`` (:func:`_seat_rise`; 0 where not
    seated or not slid)."""
    rise = np.zeros(len(slide))
    seat = sc.part_map.get(int(sc.part[seated, kp][0]))
    rows = np.flatnonzero(seated & (slide > 0))
    if seat is None or len(rows) == 0:
        return rise
    p = sc.snapped[rows, kp].astype(np.float64)
    rise[rows] = _seat_rise(target, seat, p)(p + slide[rows, None] * fwd)
    return rise


def _perch_blend(u: NDArray, line: float, width: float) -> NDArray:
    """``max(u, line)`` with its corner rounded over ``±width / 2`` (a quadratic, so the
    result and its slope are continuous): at least ``max(u, line)``, at most ``width / 8``
    more."""
    h = 0.5 * width
    x = np.asarray(u, dtype=np.float64) - line
    mid = line + (x + h) ** 2 / (4.0 * h)
    return np.where(x <= -h, line, np.where(x >= h, u, mid))


def _seat_bounds(
    sk: Skeleton, scene: Scene, seat: int, pelvis: NDArray, fwd: NDArray
) -> Callable[[NDArray], NDArray]:
    """A test of moved pelvis targets ``(n, 3)`` m: True for each that stays over the seat
    region of part ``seat``, :data:`PERCH_EDGE_MARGIN` inside its edges (or, for a pelvis
    ``pelvis (n, 3)`` that starts nearer an edge than that, no nearer than it starts), and
    that has the seat part straight below the point :data:`PERCH_EDGE_MARGIN` ahead of it
    along ``fwd (3,)`` (a round seat's region is a square: its corners are off the seat).
    Returns ``(n,)`` bool; only the second test when the part has no seat region."""
    margin = PERCH_EDGE_MARGIN * sk.stature / DEFAULT_HEIGHT
    region = next((r for r in scene.support_regions().seats if r.part == seat), None)
    down = np.tile(np.array([0.0, -1.0, 0.0], dtype=np.float32), (len(pelvis), 1))
    if region is not None:
        ax = np.asarray(region.axes, dtype=np.float64)[:, :2]
        c = np.asarray(region.center, dtype=np.float64)
        start = np.abs((np.asarray(pelvis, dtype=np.float64) - c) @ ax)
        lim = np.maximum(np.asarray(region.half_extent[:2], dtype=np.float64) - margin, start)
    start_below = _seat_below(
        scene, seat, np.asarray(pelvis, dtype=np.float64) + margin * fwd, down
    )

    def inside(p: NDArray) -> NDArray:
        p = np.asarray(p, dtype=np.float64)
        ok = _seat_below(scene, seat, p + margin * fwd, down) | ~start_below
        if region is not None:
            ok &= np.all(np.abs((p - c) @ ax) <= lim + 1e-9, axis=1)
        return ok

    return inside


def _seat_rise(
    scene: Scene, seat: int, pelvis: NDArray, base: NDArray | None = None
) -> Callable[[NDArray], NDArray]:
    """A measure of moved pelvis targets ``(n, 3)`` m: how far (m, negative down) each must
    rise to be as far from part ``seat`` as its start ``pelvis (n, 3)`` is (the distance to
    the part, not to the point straight below: 75_17's piano bench cushion is tufted, its top
    2 cm lower in the dimples, its distance within 1 cm). ``base (n,)`` m: those starts'
    distances to the part when the caller has them."""
    base = distance_to_part(scene, seat, pelvis) if base is None else base
    return lambda p: base - distance_to_part(scene, seat, p)


def _seat_below(scene: Scene, seat: int, points: NDArray, down: NDArray) -> NDArray:
    """(n,) bool: the first surface straight below each of ``points (n, 3)`` is part
    ``seat``."""
    hit = scene.raycast(points.astype(np.float32), down, max_distance=1.0)
    return np.asarray(hit.part) == seat


def _body_room(
    sk: Skeleton, pos: NDArray, scene: Scene, seat: int
) -> Callable[[NDArray, NDArray], NDArray]:
    """A test of a slide ``off (3,)`` or ``(n, 3)`` m of the reference poses ``pos (n, J, 3)``
    on the frames ``rows (n,)`` bool: True where the trunk and head (:data:`PERCH_TRUNK`,
    their capsules sampled every :data:`PERCH_BODY_SPACING`) are no deeper in the furniture
    other than the seat (a table, a counter) than before the slide plus :data:`PERCH_CLEAR`
    (synth_mouse: the lower trunk slid 1.2 cm into a standing table's edge). Always True
    when the seat is the only furniture."""
    others = [p for i, p in enumerate(scene.parts) if i != seat and p.name != "floor"]
    if not others:
        return lambda off, rows: np.ones(len(rows), dtype=bool)
    furn = Scene(others, floor=None, name=f"{scene.name}/perch-room")
    cs = capsule_samples(sk, PERCH_BODY_SPACING)
    _, names = bone_segments(sk)
    upper = np.isin(np.asarray(names)[cs.bone], PERCH_TRUNK)
    pts = cs.points(pos)[:, upper]
    rad = cs.radius[upper]

    def depth(p: NDArray) -> NDArray:
        sd, _ = trusted_signed_distance(furn, p.reshape(-1, 3))
        return np.max(rad[None] - sd.reshape(len(p), -1), axis=1)

    start = depth(pts)

    def ok(off: NDArray, rows: NDArray) -> NDArray:
        out = np.zeros(len(rows), dtype=bool)
        idx = np.flatnonzero(rows)
        if len(idx):
            off = np.broadcast_to(np.asarray(off, dtype=np.float64), (len(rows), 3))[idx]
            out[idx] = depth(pts[idx] + off[:, None]) <= np.maximum(start[idx], 0.0) + PERCH_CLEAR
        return out

    return ok


def _leg_capsules(sk: Skeleton) -> list[tuple[int, tuple[int, int, int]]]:
    """Per leg the skeleton has, its side (:data:`~manipret.retargeting.legs.LEGS`) and its
    (thigh joint, knee joint, ankle joint) indices."""
    return [
        (k, (sk.role(t), sk.role(s), sk.role(f)))
        for k, (f, t, s) in enumerate(LEGS)
        if t in sk.roles and s in sk.roles and f in sk.roles
    ]


def _leg_depths(sk, legs, hips: NDArray, ankles: NDArray, furn: Scene, fwd: NDArray) -> NDArray:
    """(n,) deepest overlap (m, 0 when clear) of the leg capsules with ``furn`` (a scene
    without floor: the seat): two-bone legs from ``hips`` to ``ankles`` ``(n, L, 3)``, bent
    forward (:func:`~manipret.retargeting.legs.capsule_depths`, the metric's sampling)."""
    depth = np.zeros(hips.shape[0])
    for k, (side, _) in enumerate(legs):
        depth = np.maximum(depth, capsule_depths(sk, side, hips[:, k], ankles[:, k], fwd, furn))
    return depth


def _perch_needs(
    sk, rot, pelvis, moved, pin_h, floor, scene: Scene, seat: int, fwd: NDArray, longest: float
) -> tuple[NDArray, NDArray]:
    """How far (m) each seated pelvis target needs to slide along ``fwd`` so that the legs,
    from the hip joints to the feet where they land, clear the target furniture, and how far
    it may: ``(need, bound)``, ``(n,)`` each, in 1 cm steps up to ``longest``.

    rot : (n, J, 4) reference rotations of the seated frames; pelvis : (n, 3) pelvis targets;
    moved : (n, J, 3) transferred joints (the feet's horizontal landing points); pin_h :
    (n, J) the feet's heights above the floor. The legs are two bones bent forward, with the
    metric's thigh and shin capsules (:func:`_leg_depths`), against the seat part alone (a
    knee under a table is the legroom's). A slid pelvis follows the seat's surface up or down
    (:func:`_seat_rise`: 75_17's piano bench cushion is 4-9 mm nearer 5 cm ahead). A frame
    may slide while it stays on the seat (:func:`_seat_bounds`) and its distance to the seat
    part, so followed, is within 5 mm of what it was (the support contact's measure); it
    needs the smallest slide within that whose legs clear (to :data:`PERCH_CLEAR`), else the
    one whose legs are least deep, or 0 when they clear where it is or the slide gains less than
    :data:`PERCH_GAIN`.
    """
    legs = _leg_capsules(sk)
    furn = Scene([scene.parts[seat]], floor=None, name=f"{scene.name}/perch")
    n = len(pelvis)
    if not legs or n == 0:
        return np.zeros(n), np.zeros(n)
    # The pelvis is the root joint (offset 0): its target is the root position.
    pos = sk.forward(rot.astype(np.float32), np.asarray(pelvis, dtype=np.float32))
    hips = np.stack([pos[:, tj] for _, (tj, _, _) in legs], axis=1).astype(np.float64)
    ankles = np.stack([moved[:, fj] for _, (_, _, fj) in legs], axis=1).astype(np.float64)
    ankles[..., 1] = floor + np.stack([pin_h[:, fj] for _, (_, _, fj) in legs], axis=1)
    base = distance_to_part(scene, seat, pelvis)
    on_seat = _seat_bounds(sk, scene, seat, pelvis, fwd)
    rise = _seat_rise(scene, seat, pelvis, base)
    body = _body_room(sk, pos, scene, seat)
    need, bound = np.zeros(n), np.zeros(n)
    best = _leg_depths(sk, legs, hips, ankles, furn, fwd)
    first = best.copy()
    live = best > PERCH_CLEAR  # frames whose legs are in the furniture
    free = np.ones(n, dtype=bool)  # frames that may still slide
    for s in np.arange(0.01, longest + 1e-9, 0.01):
        up = rise(pelvis + s * fwd)  # the pelvis follows the seat's surface
        off = s * fwd + up[:, None] * UP
        lift = np.abs(distance_to_part(scene, seat, pelvis + off) - base)
        free &= (lift <= 0.005) & on_seat(pelvis + s * fwd) & body(off, free)
        bound[free] = s
        rows = np.flatnonzero(free & live)
        if not free.any():
            break
        if len(rows) == 0:
            continue
        d = _leg_depths(sk, legs, hips[rows] + off[rows, None], ankles[rows], furn, fwd)
        better = d < best[rows] - 1e-3
        need[rows[better]] = s
        best[rows[better]] = d[better]
        live[rows[d <= PERCH_CLEAR]] = False
    need[first - best < PERCH_GAIN] = 0.0
    return need, bound
