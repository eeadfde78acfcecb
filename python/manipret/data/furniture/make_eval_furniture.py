"""Vendor the evaluation furniture from Debian's ``sweethome3d-furniture`` package.

Usage::

    cd /tmp && apt-get download sweethome3d-furniture && dpkg-deb -x sweethome3d-furniture_*.deb x
    python make_eval_furniture.py /tmp/x/usr/share/sweethome3d/furniture/BlendSwap-CC-0.sh3f

Reads each model straight from the ``.sh3f`` zip archive and its catalog entry in
``PluginFurnitureCatalog.properties``, places it the way Sweet Home 3D does (bounding box centred
on X and Z, bottom on the floor, scaled to the catalog's width × height × depth), and writes a
geometry-only OBJ (centimetres, Y up, the user side / seat front toward +Z, as in the bundled
``lbDesk`` and ``osakaChair``) with a header naming the creator, the Blend Swap page and the
licence, next to a copy of the model's own licence file. Deterministic; the output is committed,
so this is only needed to change the set. All models come from the archive's CC0 (public domain)
collection; the archive's LICENSE.TXT is ``LICENSE.TXT`` in this folder.

Two models are modified: ``technicalTableTilted`` is ``technicalTable1`` with its board turned
about its front edge (the hinge of a drafting table) so that the back rises; ``footBarDesk`` is
``lbDesk`` with a round foot bar (and two posts carrying it) added in the knee space.
"""

from __future__ import annotations

import math
import re
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent


@dataclass(frozen=True)
class Item:
    """One vendored model: output folder name, the archive's model folder, what it is."""

    name: str
    source: str
    what: str
    tilt_board_deg: float = 0.0
    #: Add a round foot bar: (height above the floor, distance behind the front edge), cm.
    foot_bar_cm: tuple[float, float] | None = None


ITEMS: tuple[Item, ...] = (
    # Tables and desks.
    Item(
        "raziDesk",
        "desk",
        "desk with a drawer pedestal (left), a side tower with shelves, a shelf in the knee space",
    ),
    Item("trestleTable", "table", "long (2.35 m) trestle table, a low stretcher (foot rest)"),
    Item("technicalTable", "technicalTable1", "wide technical table on T-legs, flat top"),
    Item(
        "technicalTableTilted",
        "technicalTable1",
        "technicalTable1 with its board tilted 15 degrees about the front edge",
        tilt_board_deg=15.0,
    ),
    Item("standingTable", "technicalTable2", "standing-height technical table, cross bar"),
    Item(
        "footBarDesk",
        "lbDesk",
        "lbDesk with a 3 cm round foot bar between its legs, 10 cm high, 25 cm behind the edge",
        foot_bar_cm=(10.0, 25.0),
    ),
    Item("oakTable", "oakTable", "round dining table on a central pedestal"),
    Item("islandCounter", "islandExtension", "kitchen island: shelves below, counter overhang"),
    # Seats.
    Item("officeArmchair", "armchair", "office chair with armrests, sled base"),
    Item("stackingChair", "chair2", "stacking chair, no armrests"),
    Item("barStoolBackrest", "stool", "bar stool with a small backrest and a foot ring"),
    Item("swivelStool", "silla2", "swivel counter stool with a backrest, central column"),
    Item("woodStool", "stool2", "tall wooden stool without backrest, two rungs"),
    Item("tulipArmchair", "designChair", "tulip armchair on a single foot"),
    Item("clubArmchair", "armchair2", "upholstered club armchair, wide armrests"),
    Item("foldingStool", "foldingChair", "folding camp stool (X legs), no backrest"),
    Item("loungeArmchair", "modernArmchair", "low lounge armchair, reclined seat"),
    Item("pianoBench", "pianoBench", "piano bench: wide, no backrest"),
)


def read_catalog(z: zipfile.ZipFile) -> dict[str, dict[str, str]]:
    """Catalog entries keyed by model folder (``desk``, ``table``, …)."""
    by_id: dict[str, dict[str, str]] = {}
    text = z.read("PluginFurnitureCatalog.properties").decode("latin-1")
    for line in text.splitlines():
        m = re.match(r"(\w+)#(\d+)=(.*)", line.strip())
        if m:
            by_id.setdefault(m.group(2), {})[m.group(1)] = m.group(3)
    out: dict[str, dict[str, str]] = {}
    for entry in by_id.values():
        model = entry.get("model", "")
        parts = model.strip("/").split("/")
        if len(parts) == 3:
            out[parts[1]] = entry
    return out


def licence_file(z: zipfile.ZipFile, folder: str) -> tuple[str, str, str]:
    """(archive path of the model's licence file, Blend Swap URL, licence name)."""
    names = [
        n
        for n in z.namelist()
        if n.startswith(f"blendswap-cc-0/{folder}/") and "licen" in n.lower()
    ]
    obj_head = z.read(f"blendswap-cc-0/{folder}/{folder}.obj")[:2000].decode("utf-8", "replace")
    if not names:  # no licence file: the OBJ header names the page; the archive is all CC0
        m = re.search(r"https?://(?:www\.)?blendswap\.com/blends?/(?:view/)?(\d+)", obj_head)
        url = f"https://www.blendswap.com/blends/view/{m.group(1)}" if m else ""
        return "", url, "CC0 1.0 (archive LICENSE.TXT)"
    path = names[0]
    text = z.read(path).decode("utf-8", "replace")
    url = ""
    m = re.search(r"https?://(?:www\.)?blendswap\.com/blends?/view/(\d+)", text)
    if m:
        url = f"https://www.blendswap.com/blends/view/{m.group(1)}"
    else:
        m = re.search(r"/(\d+) - ", "/" + path.rsplit("/", 1)[-1])
        if m:
            url = f"https://www.blendswap.com/blend/{m.group(1)}"
    lic = (
        "CC0 1.0"
        if re.search(r"Creative\s*Commons\s*Zero|CC0|CC-0|publicdomain/zero", text)
        else "?"
    )
    return path, url, lic


def load_model(z: zipfile.ZipFile, folder: str) -> tuple[np.ndarray, np.ndarray]:
    """Raw vertices (n, 3) float64 and faces (m, 3) int64 of the archive's OBJ."""
    blob = z.read(f"blendswap-cc-0/{folder}/{folder}.obj")
    mesh: Any = trimesh.load(
        trimesh.util.wrap_as_stream(blob),
        file_type="obj",
        force="mesh",
        process=False,
        skip_materials=True,
    )
    return np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)


def place(v: np.ndarray, entry: dict[str, str]) -> tuple[np.ndarray, np.ndarray]:
    """Sweet Home 3D placement: rotate by ``modelRotation``, centre X/Z, bottom at 0, scale the
    box to width (X) × height (Y) × depth (Z), cm. Returns the vertices and the scale used."""
    if "modelRotation" in entry:
        r = np.array([float(x) for x in entry["modelRotation"].split()]).reshape(3, 3)
        v = v @ r.T
    lo, hi = v.min(0), v.max(0)
    target = np.array([float(entry["width"]), float(entry["height"]), float(entry["depth"])])
    scale = target / (hi - lo)
    c = (lo + hi) / 2
    out = (v - np.array([c[0], lo[1], c[2]])) * scale
    return out, scale


def tilt_board(v: np.ndarray, f: np.ndarray, deg: float) -> np.ndarray:
    """Turn the largest near-horizontal top component (the board) about its front (+Z) bottom
    edge so that its back (-Z) rises by ``depth · sin(deg)``."""
    _, weld = trimesh.grouping.unique_rows(np.round(v, 3))  # faces of one slab share positions
    mesh = trimesh.Trimesh(v, weld[f], process=False)
    labels = trimesh.graph.connected_component_labels(mesh.face_adjacency, node_count=len(f))
    best, best_area = -1, 0.0
    top = v[:, 1].max()
    for lab in np.unique(labels):
        idx = np.unique(f[labels == lab])
        ext = v[idx].max(0) - v[idx].min(0)
        if v[idx, 1].max() >= top - 0.5 and ext[0] * ext[2] > best_area:
            best, best_area = lab, float(ext[0] * ext[2])
    idx = np.unique(f[labels == best])
    y0, z0 = v[idx, 1].min(), v[idx, 2].max()
    a = math.radians(deg)
    out = v.copy()
    dy, dz = v[idx, 1] - y0, v[idx, 2] - z0
    out[idx, 1] = y0 + dy * math.cos(a) - dz * math.sin(a)
    out[idx, 2] = z0 + dy * math.sin(a) + dz * math.cos(a)
    return out


def add_foot_bar(
    v: np.ndarray, f: np.ndarray, height: float, behind: float
) -> tuple[np.ndarray, np.ndarray]:
    """Append a 3 cm round bar along X between the legs (the X extent of the vertices below
    30 cm), its axis ``height`` above the floor and ``behind`` the front (+Z) edge, with a
    3 × 3 cm post from the floor to it at each end (cm)."""
    low = v[v[:, 1] < 30.0]
    x0, x1 = float(low[:, 0].min()), float(low[:, 0].max())
    z = float(v[:, 2].max()) - behind
    bar = trimesh.creation.cylinder(radius=1.5, height=x1 - x0, sections=16)
    bar.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [0, 1, 0]))
    bar.apply_translation([(x0 + x1) / 2, height, z])
    parts = [bar]
    for x in (x0 + 1.5, x1 - 1.5):
        parts.append(trimesh.creation.box(extents=[3.0, height, 3.0]))
        parts[-1].apply_translation([x, height / 2, z])
    out_v, out_f = [v], [f]
    n = len(v)
    for p in parts:
        out_v.append(np.asarray(p.vertices))
        out_f.append(np.asarray(p.faces) + n)
        n += len(p.vertices)
    return np.vstack(out_v), np.vstack(out_f)


def write_obj(path: Path, v: np.ndarray, f: np.ndarray, header: list[str]) -> None:
    lines = [f"# {h}".rstrip() for h in header]
    lines += [f"v {x:.4f} {y:.4f} {z:.4f}" for x, y, z in v]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def main(sh3f: str) -> None:
    with zipfile.ZipFile(sh3f) as z:
        cat = read_catalog(z)
        for it in ITEMS:
            entry = cat[it.source]
            v, f = load_model(z, it.source)
            v, scale = place(v, entry)
            if it.tilt_board_deg:
                v = tilt_board(v, f, it.tilt_board_deg)
            if it.foot_bar_cm is not None:
                v, f = add_foot_bar(v, f, *it.foot_bar_cm)
            lic_path, url, lic = licence_file(z, it.source)
            out = HERE / it.name
            out.mkdir(exist_ok=True)
            header = [
                f"{it.name}.obj: {it.what}",
                f"Sweet Home 3D catalog: {entry.get('name')!r} ({entry.get('category')}),",
                f"  model {entry['model']} in BlendSwap-CC-0.sh3f of Debian sweethome3d-furniture",
                f"Created by {entry.get('creator')}" + (f", {url}" if url else ""),
                "As packaged for Sweet Home 3D by eTeks; for manipret placed as",
                f"  Sweet Home 3D places it (scale {scale.round(4).tolist()}), geometry only"
                + (f", board tilted {it.tilt_board_deg:g} deg" if it.tilt_board_deg else "")
                + (", foot bar added" if it.foot_bar_cm else ""),
                "Units: cm, Y up, user side toward +Z.",
                "",
                "This file is distributed under CC-0 Creative Commons Zero (Public Domain) license:",
                "See http://creativecommons.org/choose/zero/",
                "",
            ]
            write_obj(out / f"{it.name}.obj", v, f, header)
            if lic_path:
                (out / lic_path.rsplit("/", 1)[-1]).write_bytes(z.read(lic_path))
            print(f"{it.name}: {len(f)} triangles, {lic}, {url}")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
