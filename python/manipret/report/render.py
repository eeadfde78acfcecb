"""Pictures: Figure-1-style comparisons and contact-error timelines, as PNG (matplotlib, Agg).

No display is needed: figures are drawn on an Agg canvas and written atomically. Scene
coordinates (Y up, +Z forward) are drawn with matplotlib's Z up as ``(x, −z, y)``, a proper
rotation, so nothing is mirrored.
"""

from __future__ import annotations

import io
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection
from numpy.typing import ArrayLike, NDArray

from manipret.errors import InputError
from manipret.io.atomic import atomic_write

__all__ = [
    "PART_COLOURS",
    "CONTACT_COLOURS",
    "render_comparison",
    "render_volume",
    "capsule_triangles",
    "plot_timeline",
    "decimate",
]

#: Face colours of parts by role (RGB).
PART_COLOURS: dict[str, tuple[float, float, float]] = {
    "task": (0.80, 0.58, 0.35),
    "support": (0.45, 0.62, 0.85),
    "other": (0.65, 0.65, 0.65),
}
#: Contact marker colours by status.
CONTACT_COLOURS: dict[str, str] = {"kept": "#1a9850", "sacrificed": "#d73027", "ignored": "#969696"}
_KIND_MARKERS = {"manipulation": "*", "support": "o", "auxiliary": "s"}
_LIGHT = np.array([0.35, -0.55, 0.75]) / np.linalg.norm([0.35, -0.55, 0.75])
_MAX_FACES = 2500  # per part: keeps a comparison figure well under a second


def _plot(p: NDArray[Any]) -> NDArray[np.float64]:
    """Scene (x, y, z) → plot (x, −z, y)."""
    p = np.asarray(p, dtype=np.float64)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def decimate(
    vertices: ArrayLike, faces: ArrayLike, max_faces: int = _MAX_FACES
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Vertex-clustering decimation for drawing: at most ``max_faces`` triangles.

    Vertices are snapped to a grid whose cell grows until few enough faces survive; faces that
    collapse are dropped. Deterministic. Returns ``(vertices (V', 3), faces (T', 3))``.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if len(f) <= max_faces:
        return v, f
    extent = float(np.ptp(v, axis=0).max()) or 1.0
    cell = extent / 200.0
    while True:
        keys = np.floor((v - v.min(axis=0)) / cell).astype(np.int64)
        _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
        inverse = inverse.reshape(-1)
        counts = np.bincount(inverse)
        nv = np.zeros((len(first), 3))
        np.add.at(nv, inverse, v)
        nv /= counts[:, None]
        nf = inverse[f]
        ok = (nf[:, 0] != nf[:, 1]) & (nf[:, 1] != nf[:, 2]) & (nf[:, 0] != nf[:, 2])
        nf = nf[ok]
        if len(nf):
            _, keep = np.unique(np.sort(nf, axis=1), axis=0, return_index=True)
            nf = nf[np.sort(keep)]
        if len(nf) <= max_faces:
            return nv, nf
        cell *= 1.4


def _shaded(tris: NDArray[np.float64], rgb: tuple[float, float, float]) -> NDArray[np.float64]:
    """Per-face RGBA with two-sided Lambert shading (plot coordinates)."""
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    shade = 0.45 + 0.55 * np.abs(n @ _LIGHT)
    out = np.empty((len(tris), 4))
    out[:, :3] = np.clip(np.asarray(rgb)[None] * shade[:, None], 0, 1)
    out[:, 3] = 0.9
    return out


def _check_pose(name: str, positions: ArrayLike, skeleton: Any) -> NDArray[np.float64]:
    p = np.asarray(positions, dtype=np.float64)
    if p.shape != (len(skeleton), 3):
        raise InputError(f"{name}: shape {p.shape}, expected ({len(skeleton)}, 3)")
    if not np.isfinite(p).all():
        raise InputError(f"{name}: contains NaN or Inf")
    return p


def _field(c: Any, key: str, default: Any = None) -> Any:
    if isinstance(c, Mapping):
        return c.get(key, default)
    return getattr(c, key, default)


def _contacts(contacts: Sequence[Any] | None, skeleton: Any) -> list[tuple[int, str, str]]:
    """``[(joint index, status, kind)]`` from contact mappings or objects."""
    out = []
    for i, c in enumerate(contacts or []):
        joint = _field(c, "joint")
        if joint is None:
            raise InputError(f"contacts[{i}]: no 'joint'")
        j = skeleton.index(joint) if isinstance(joint, str) else int(joint)
        if not 0 <= j < len(skeleton):
            raise InputError(f"contacts[{i}]: joint {joint} out of range")
        status = _field(c, "status")
        if status is None:
            kept = _field(c, "kept")
            status = "ignored" if kept is None else ("kept" if kept else "sacrificed")
        if status not in CONTACT_COLOURS:
            raise InputError(
                f"contacts[{i}]: status {status!r}, expected one of {list(CONTACT_COLOURS)}"
            )
        out.append((j, str(status), str(_field(c, "kind", "support"))))
    return out


def _save(fig: Figure, path: str | os.PathLike[str], dpi: float) -> None:
    buf = io.BytesIO()
    FigureCanvasAgg(fig)
    fig.savefig(buf, format="png", dpi=dpi)
    with atomic_write(path, "wb") as f:
        f.write(buf.getvalue())


def _size(size: tuple[int, int]) -> tuple[int, int]:
    w, h = (int(s) for s in size)
    if w < 100 or h < 100 or w > 8000 or h > 8000:
        raise InputError(f"size: {size} pixels, expected 100–8000 each way")
    return w, h


def _panel(
    ax: Any,
    scene: Any,
    pose: NDArray[np.float64],
    skeleton: Any,
    contacts: list[tuple[int, str, str]],
    centre: NDArray[np.float64],
    half: float,
    title: str,
) -> None:
    ax.computed_zorder = False  # furniture first, then the body on top: always visible
    floor = getattr(scene, "floor", None)
    lo, hi = centre - half, centre + half
    if floor is not None:
        # A light grid on the floor, in plot coordinates (the floor is plot z = floor).
        ticks = np.arange(np.floor(lo[0] * 2) / 2, hi[0] + 1e-9, 0.5)
        yt = np.arange(np.floor(lo[1] * 2) / 2, hi[1] + 1e-9, 0.5)
        segs = [[(x, lo[1], floor), (x, hi[1], floor)] for x in ticks]
        segs += [[(lo[0], y, floor), (hi[0], y, floor)] for y in yt]
        ax.add_collection3d(Line3DCollection(segs, colors="#d0d0d0", linewidths=0.6))
    for part in _furniture(scene):
        v, f = decimate(part.vertices, part.faces)
        tris = _plot(v)[f]
        rgb = PART_COLOURS.get(part.role, PART_COLOURS["other"])
        ax.add_collection3d(
            Poly3DCollection(tris, facecolors=_shaded(tris, rgb), edgecolors="none", linewidths=0)
        )
    pp = _plot(pose)
    par = np.asarray(skeleton.parents)
    bones = [c for c in range(1, len(par)) if par[c] >= 0]
    names = skeleton.names
    colours = [
        "#2166ac" if names[c].startswith("Left") else "#b35806" if names[c].startswith("Right")
        else "#222222"
        for c in bones
    ]  # fmt: skip
    ax.add_collection3d(
        Line3DCollection([[pp[par[c]], pp[c]] for c in bones], colors=colours, linewidths=2.6)
    )
    ax.scatter(*pp.T, s=6, c="#222222", depthshade=False)
    for j, status, kind in contacts:
        ax.scatter(
            *pp[j],
            s=140 if kind == "manipulation" else 70,
            c=CONTACT_COLOURS[status],
            marker=_KIND_MARKERS.get(kind, "o"),
            edgecolors="black",
            linewidths=0.6,
            depthshade=False,
        )
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect((1, 1, 1), zoom=1.3)
    ax.set_axis_off()
    ax.set_title(title, fontsize=12)


def _furniture(scene: Any) -> list[Any]:
    """The parts to draw: all but the floor part (the floor is drawn as a grid, and its 20 m
    quad would swamp the view)."""
    return [p for p in getattr(scene, "parts", []) if p.name != "floor"]


def _extent(scene: Any, pose: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    pts = [_plot(pose)]
    pts += [_plot(p.vertices) for p in _furniture(scene)]
    allp = np.concatenate(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    floor = getattr(scene, "floor", None)
    if floor is not None:
        lo[2] = min(lo[2], floor)
    return (lo + hi) / 2, float((hi - lo).max()) / 2


def render_comparison(
    path: str | os.PathLike[str],
    source_scene: Any,
    source_positions: ArrayLike,
    target_scene: Any,
    target_positions: ArrayLike,
    skeleton: Any,
    contacts: Sequence[Any] | None = None,
    *,
    title: str | None = None,
    manipulating: bool | None = None,
    source_contacts: Sequence[Any] | None = None,
    size: tuple[int, int] = (1400, 700),
    dpi: float = 100.0,
    elev: float = 16.0,
    azim: float = -35.0,
) -> None:
    """Source pose in the source scene beside the retargeted pose in the target scene (PNG).

    Parameters
    ----------
    path : output ``.png``, written atomically.
    source_scene, target_scene : :class:`manipret.scene.scene.Scene` (metres, Y up).
    source_positions, target_positions : (J, 3) world joint positions, metres.
    skeleton : the :class:`manipret.Skeleton` of both poses (for bones and joint names).
    contacts : contacts of the retargeted pose, each a mapping or an object with ``joint``
        (index or name), ``kept`` (bool) or ``status`` (``"kept"``, ``"sacrificed"``,
        ``"ignored"``), and optionally ``kind`` (``"manipulation"``, ``"support"``,
        ``"auxiliary"``: marker shape). Drawn at the joint in both panels, unless
        ``source_contacts`` gives the source panel its own.
    title : figure title; ``manipulating`` adds "manipulating" / "not manipulating".
    size : pixels (width, height) at ``dpi``. ``elev``, ``azim`` : the view, same in both panels.

    Both panels share view and scale, so sizes compare.
    """
    src = _check_pose("source_positions", source_positions, skeleton)
    tgt = _check_pose("target_positions", target_positions, skeleton)
    w, h = _size(size)
    tc = _contacts(contacts, skeleton)
    sc = tc if source_contacts is None else _contacts(source_contacts, skeleton)
    (c0, h0), (c1, h1) = _extent(source_scene, src), _extent(target_scene, tgt)
    half = max(h0, h1) * 1.02

    fig = Figure(figsize=(w / dpi, h / dpi), dpi=dpi)
    label = {True: "manipulating", False: "not manipulating", None: None}[manipulating]
    head = " — ".join(s for s in (title, label) if s)
    if head:
        fig.suptitle(head, fontsize=14, y=1.0 - 8.0 / h, va="top")
    names = (
        f"source: {getattr(source_scene, 'name', 'scene')}",
        f"retargeted: {getattr(target_scene, 'name', 'scene')}",
    )
    for k, (scene, pose, cs, centre, name) in enumerate(
        ((source_scene, src, sc, c0, names[0]), (target_scene, tgt, tc, c1, names[1]))
    ):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        ax.view_init(elev=elev, azim=azim)
        _panel(ax, scene, pose, skeleton, cs, centre, half, name)
    handles = [
        Line2D([], [], marker="o", ls="", color=c, markeredgecolor="black", label=s)
        for s, c in CONTACT_COLOURS.items()
        if any(st == s for _, st, _ in tc + sc)
    ]
    handles += [
        Line2D([], [], marker=m, ls="", color="white", markeredgecolor="black", label=kind)
        for kind, m in _KIND_MARKERS.items()
        if any(kd == kind for _, _, kd in tc + sc)
    ]
    if handles:
        fig.legend(handles=handles, loc="lower center", ncol=len(handles), frameon=False)
    # Margins in pixels, so the titles and legend keep clear of the panels at any size.
    top = 1.0 - (75.0 if head else 40.0) / h
    fig.subplots_adjust(left=0.0, right=1.0, bottom=40.0 / h, top=top, wspace=0.0)
    _save(fig, path, dpi)


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """``[(start, stop)]`` of the true runs of a boolean array."""
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    return list(zip(np.nonzero(d == 1)[0].tolist(), np.nonzero(d == -1)[0].tolist(), strict=True))


def plot_timeline(
    path: str | os.PathLike[str],
    contact_error: ArrayLike | Mapping[str, ArrayLike],
    labels: ArrayLike | None = None,
    fps: float = 30.0,
    *,
    names: Sequence[str] | None = None,
    goals: Mapping[str, float] | None = None,
    title: str | None = "Contact error of kept contacts",
    size: tuple[int, int] = (1200, 520),
    dpi: float = 100.0,
) -> None:
    """Contact error and manipulation labels over time (PNG).

    Parameters
    ----------
    path : output ``.png``, written atomically.
    contact_error : (F, C) metres, NaN where a contact is not kept (drawn as gaps), or
        ``{name: (F,) metres}``.
    labels : (F,) bool, manipulating frames (shaded, and a strip below).
    fps : frames per second (x axis in seconds).
    names : C curve names for an array input (default ``contact 0``…).
    goals : horizontal goal lines ``{label: metres}``; default the issue-5 bounds
        (manipulation 5 mm, support 1 cm).
    """
    if isinstance(contact_error, Mapping):
        names = [str(k) for k in contact_error]
        cols = [np.asarray(v, dtype=np.float64) for v in contact_error.values()]
        if any(c.ndim != 1 for c in cols) or len({len(c) for c in cols}) > 1:
            raise InputError("contact_error: every dict value must be (F,) of the same F")
        err = np.stack(cols, axis=1) if cols else np.zeros((0, 0))
    else:
        err = np.asarray(contact_error, dtype=np.float64)
        if err.ndim == 1:
            err = err[:, None]
        if err.ndim != 2:
            raise InputError(f"contact_error: shape {err.shape}, expected (F, C)")
        names = list(names) if names is not None else [f"contact {i}" for i in range(err.shape[1])]
        if len(names) != err.shape[1]:
            raise InputError(f"names: {len(names)} names for {err.shape[1]} contacts")
    f = len(err)
    if f == 0:
        raise InputError("contact_error: no frames")
    if not (fps > 0 and np.isfinite(fps)):
        raise InputError(f"fps must be positive and finite, got {fps}")
    lab = None
    if labels is not None:
        lab = np.asarray(labels, dtype=bool)
        if lab.shape != (f,):
            raise InputError(f"labels: shape {lab.shape}, expected ({f},)")
    w, h = _size(size)
    goals = {"manipulation goal": 0.005, "support goal": 0.01} if goals is None else goals

    fig = Figure(figsize=(w / dpi, h / dpi), dpi=dpi)
    gs = fig.add_gridspec(2, 1, height_ratios=(6, 1), hspace=0.08)
    ax = fig.add_subplot(gs[0])
    strip = fig.add_subplot(gs[1], sharex=ax)
    t = np.arange(f) / fps
    if lab is not None:
        for a, b in _runs(lab):
            ax.axvspan(t[a] - 0.5 / fps, t[b - 1] + 0.5 / fps, color="#fdd49e", alpha=0.5, lw=0)
    for i, name in enumerate(names):
        ax.plot(t, err[:, i] * 1000.0, lw=1.6, label=name)
    for k, (gname, g) in enumerate(goals.items()):
        ax.axhline(g * 1000.0, ls="--", lw=1.0, color=("#d73027", "#4575b4", "#555555")[k % 3],
                   label=f"{gname} ({g * 1000:g} mm)")  # fmt: skip
    ax.set_ylabel("error (mm)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.tick_params(labelbottom=False)
    if title:
        ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8, ncol=2 if len(names) > 4 else 1)
    if lab is not None:
        strip.imshow(
            lab[None].astype(float),
            aspect="auto",
            cmap="Oranges",
            vmin=0,
            vmax=1.4,
            extent=(t[0] - 0.5 / fps, t[-1] + 0.5 / fps, 0, 1),
            interpolation="nearest",
        )
    strip.set_yticks([0.5], ["manipulating"])
    strip.set_xlabel("time (s)")
    fig.subplots_adjust(left=0.11, right=0.98, top=0.92, bottom=0.12)
    _save(fig, path, dpi)


# ----------------------------------------------------------------------------- body volume


def capsule_triangles(
    skeleton: Any, positions: ArrayLike, *, sides: int = 12
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The body volume of :mod:`manipret.body.capsules` as triangles, for drawing.

    positions : (J, 3) world joint positions, metres. Returns ``(T, 3, 3)`` float64 triangle
    corners (scene coordinates, metres) and ``(T,)`` int64 bone index (into
    :func:`~manipret.body.capsules.body_capsules`) of each triangle.
    """
    import trimesh

    from manipret.body.capsules import body_capsules

    p = _check_pose("positions", positions, skeleton)
    bones, radii = body_capsules(skeleton)
    tris, owner = [], []
    for k, ((a, b), r) in enumerate(zip(bones, radii, strict=True)):
        d = p[b] - p[a]
        length = float(np.linalg.norm(d))
        cap = trimesh.creation.capsule(height=max(length, 1e-6), radius=float(r),
                                       count=[sides, sides])  # fmt: skip
        # trimesh's capsule runs along +Z from z = 0 to z = height (caps beyond).
        m = np.eye(4)
        if length > 1e-9:
            m = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], d / length)
        m[:3, 3] = p[a]
        v = trimesh.transform_points(cap.vertices, m)
        tris.append(v[cap.faces])
        owner.append(np.full(len(cap.faces), k))
    if not tris:
        return np.zeros((0, 3, 3)), np.zeros(0, dtype=np.int64)
    return np.concatenate(tris), np.concatenate(owner)


_VIEW_NAMES = {(0.0, 0.0): "from the left", (0.0, 90.0): "from behind", (89.0, 90.0): "from above",
               (0.0, -90.0): "from the front"}  # fmt: skip


def render_volume(
    path: str | os.PathLike[str],
    scene: Any,
    positions: ArrayLike,
    skeleton: Any,
    *,
    title: str | None = None,
    focus: ArrayLike | None = None,
    half: float = 0.45,
    highlight: Sequence[str] = (),
    views: Sequence[tuple[float, float]] = ((0.0, 0.0), (0.0, 90.0), (89.0, 90.0)),
    size: tuple[int, int] = (1500, 560),
    dpi: float = 100.0,
) -> None:
    """One pose in its scene with its capsules, from several views, depth-sorted together with
    the furniture (a capsule inside a part is hidden by it), PNG.

    focus : (3,) point (m) the views centre on, ``half`` metres each way (default: the whole
    scene and body). highlight : bones ``"Parent>Child"`` drawn red (e.g. the penetrating
    ones), the others light grey. views : ``(elevation, azimuth)`` degrees per panel
    (default: from the body's left side, from behind, from above, for a body facing +Z).
    """
    from manipret.body.capsules import body_capsules

    pose = _check_pose("positions", positions, skeleton)
    w, h = _size(size)
    tri_b, owner = capsule_triangles(skeleton, pose)
    bones, _ = body_capsules(skeleton)
    names = [f"{skeleton.names[a]}>{skeleton.names[b]}" for a, b in bones]
    red = np.array([n in set(highlight) for n in names])
    body_rgb = np.where(red[owner][:, None], [[0.85, 0.15, 0.1]], [[0.82, 0.82, 0.78]])
    tris, cols = [_plot(tri_b)], [_shaded_rgb(_plot(tri_b), body_rgb)]
    for part in _furniture(scene):
        v, f = decimate(part.vertices, part.faces)
        t = _plot(v)[f]
        rgb = np.tile(PART_COLOURS.get(part.role, PART_COLOURS["other"]), (len(t), 1))
        tris.append(t)
        cols.append(_shaded_rgb(t, rgb, alpha=0.6))
    allt, allc = np.concatenate(tris), np.concatenate(cols)
    if focus is None:
        centre, extent = _extent(scene, pose)
    else:
        centre, extent = _plot(np.asarray(focus, dtype=np.float64)), float(half)
    fig = Figure(figsize=(w / dpi, h / dpi), dpi=dpi)
    if title:
        fig.suptitle(title, fontsize=12)
    for k, (elev, azim) in enumerate(views):
        ax = fig.add_subplot(1, len(views), k + 1, projection="3d")
        ax.view_init(elev=elev, azim=azim)
        ax.add_collection3d(Poly3DCollection(allt, facecolors=allc, edgecolors="none"))
        lo, hi = centre - extent, centre + extent
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        ax.set_box_aspect((1, 1, 1), zoom=1.2)
        ax.set_axis_off()
        ax.set_title(_VIEW_NAMES.get((elev, azim), f"elev {elev:g}°, azim {azim:g}°"), fontsize=9)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.0, top=0.9, wspace=0.0)
    _save(fig, path, dpi)


def _shaded_rgb(tris: NDArray[np.float64], rgb: NDArray[Any], alpha: float = 1.0) -> NDArray:
    """Per-face RGBA of per-face colours ``rgb (T, 3)``, two-sided Lambert shading."""
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    shade = 0.45 + 0.55 * np.abs(n @ _LIGHT)
    out = np.empty((len(tris), 4))
    out[:, :3] = np.clip(np.asarray(rgb, dtype=np.float64) * shade[:, None], 0, 1)
    out[:, 3] = alpha
    return out
