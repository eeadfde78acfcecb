"""Write the seed corpus (fuzz/corpus/TARGET/) and the regression inputs of the defects of
issue 11 (fuzz/crashes/TARGET/): ``python3 -m fuzz.make_corpus``. Deterministic; the files are
committed, this script says where each came from."""

from __future__ import annotations

import io
import json
import shutil
import zipfile
from pathlib import Path

import numpy as np

from fuzz.harness import BOX_OBJ, pack_model

HERE = Path(__file__).parent
REPO = HERE.parent
HEAD = "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"


def _wide(n: int, frames: int = 1) -> str:
    out = ["HIERARCHY", "ROOT Hips", "{", "OFFSET 0 0 0", HEAD]
    for i in range(n):
        out += [f"JOINT j{i}", "{", "OFFSET 0 1 0", "CHANNELS 1 Zrotation", "End Site", "{",
                "OFFSET 0 1 0", "}", "}"]  # fmt: skip
    out += ["}", "MOTION", f"Frames: {frames}", "Frame Time: 0.033333"]
    out += [" ".join(["0"] * (6 + n))] * frames
    return "\n".join(out) + "\n"


def _deep(n: int) -> str:
    out = ["HIERARCHY", "ROOT Hips", "{", "OFFSET 0 0 0", HEAD]
    for i in range(n):
        out += [f"JOINT j{i}", "{", "OFFSET 0 0.01 0", "CHANNELS 1 Zrotation"]
    out += ["}"] * (n + 1) + [
        "MOTION",
        "Frames: 1",
        "Frame Time: 0.033333",
        " ".join(["0"] * (6 + n)),
    ]
    return "\n".join(out) + "\n"


def bvh() -> tuple[dict[str, bytes], dict[str, bytes]]:
    seeds = {p.name: p.read_bytes() for p in sorted((REPO / "tests" / "data").glob("*.bvh"))}
    seeds["wide3.bvh"] = _wide(3, 4).encode()
    cmu = (REPO / "tests" / "data" / "cmu_names.bvh").read_text()
    no_channels = "\n".join(ln for ln in cmu.splitlines() if "CHANNELS" not in ln)
    no_channels = no_channels.split("Frames:")[0] + "Frames: 24000000\nFrame Time: 0.0083333\n"
    small = _wide(2)
    crashes = {
        "no_channels_24M_frames.bvh": no_channels.encode(),
        "channels_superscript_count.bvh": small.replace("CHANNELS 1", "CHANNELS ³", 1).encode(),
        "frame_time_1e-320.bvh": small.replace("0.033333", "1e-320").encode(),
        "offset_1e39.bvh": small.replace("OFFSET 0 1 0", "OFFSET 1e39 1 0", 1).encode(),
        "deep_2000.bvh": _deep(2000).encode(),
        "wide_10001.bvh": _wide(5001).encode(),
        "deep_1000_saves.bvh": _deep(1000).encode(),
    }
    return seeds, crashes


def _scene(**part) -> bytes:
    spec = {"name": "box", "role": "other", "mesh": "box.obj", **part}
    return json.dumps({"floor": None, "parts": [spec]}).encode()


def scene() -> tuple[dict[str, bytes], dict[str, bytes]]:
    seeds = {
        "box.json": _scene(),
        "box_task.json": json.dumps(
            {
                "name": "t",
                "units": "cm",
                "up": "z",
                "floor": 0,
                "parts": [
                    {
                        "name": "desk",
                        "role": "task",
                        "mesh": "box.obj",
                        "position": [0, 0, 70],
                        "yaw_deg": 30,
                        "scale": [120, 60, 3],
                        "task_plane": {"point": [0, 0, 73], "normal": [0, 0, 1]},
                    }
                ],
            }
        ).encode(),  # fmt: skip
    }
    crashes = {
        "units_list.json": json.dumps({"units": ["m"], "parts": []}).encode(),
        "mesh_name_300.json": _scene(mesh="a" * 300 + ".obj"),
        "mesh_name_nul.json": _scene(mesh="box\u0000.obj"),
        "mesh_absolute.json": _scene(mesh="/etc/hostname"),
        "mesh_dotdot.json": _scene(mesh="../../../../etc/hostname"),
        "nested_100k.json": b"[" * 100_000 + b"]" * 100_000,
        "huge_int.json": b'{"floor": ' + b"9" * 5000 + b"}",
        "scale_1e12.json": _scene(scale=1e12),
        "floor_int_beyond_float.json": b'{"floor": ' + b"9" * 400 + b', "parts": []}',
    }
    return seeds, crashes


def mesh() -> tuple[dict[str, bytes], dict[str, bytes]]:
    import trimesh

    from fuzz.harness import MESH_FORMATS

    tm = trimesh.load(io.BytesIO(BOX_OBJ.encode()), file_type="obj", process=False)
    seeds = {}
    for k, suffix in enumerate(MESH_FORMATS):
        kw = {"encoding": "ascii"} if suffix == ".ply" else {}
        blob = tm.export(file_type=suffix[1:], **kw)
        seeds[f"box{suffix}"] = bytes([k]) + (blob.encode() if isinstance(blob, str) else blob)
    seeds["box_binary.ply"] = bytes([1]) + tm.export(file_type="ply", encoding="binary")
    obj = bytes([0])
    crashes = {
        "obj_two_numbers.obj": obj + b"v 0 1\nv 1 0 0\nv 0 0 1\nf 1 2 3\n",
        "obj_float32_overflow.obj": obj + BOX_OBJ.replace("v 1 1 1", "v 1e39 1 1").encode(),
    }
    return seeds, crashes


def model() -> tuple[dict[str, bytes], dict[str, bytes]]:
    models = REPO / "python" / "manipret" / "data" / "models"
    seeds = {}
    for name in ("classifier", "regressor"):
        seeds[f"{name}.bin"] = pack_model((models / f"{name}.json").read_bytes(),
                                          (models / f"{name}.npz").read_bytes())  # fmt: skip
    cj = (models / "classifier.json").read_bytes()
    doc = json.loads(cj)
    name, entry = next(iter(doc["arrays"].items()))

    def npz(members: dict[str, bytes], method: int = zipfile.ZIP_DEFLATED) -> bytes:
        b = io.BytesIO()
        with zipfile.ZipFile(b, "w", method) as z:
            for k, v in members.items():
                z.writestr(zipfile.ZipInfo(k + ".npy", date_time=(2026, 1, 1, 0, 0, 0)), v)
        return b.getvalue()

    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": "<f8", "fortran_order": False, "shape": tuple(entry["shape"])}
    )
    bomb = io.BytesIO()
    info = zipfile.ZipInfo(name + ".npy", date_time=(2026, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_DEFLATED
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as z, z.open(info, "w") as f:
        f.write(header.getvalue())
        for _ in range(64):
            f.write(bytes(2**20))  # 64 MiB of zeros, about 64 KB compressed
    cnpz = (models / "classifier.npz").read_bytes()
    corrupt = bytearray(cnpz)
    for i in range(60, 120):
        corrupt[i] ^= 0x5A
    stored = bytearray(npz({name: b"\x93NUMPY\x01\x00\x10\x00{1: (((((((((\n"}, zipfile.ZIP_STORED))
    aes = bytearray(cnpz)
    aes[8:10] = (99).to_bytes(2, "little")
    cd = aes.rfind(b"PK\x01\x02")
    aes[cd + 10 : cd + 12] = (99).to_bytes(2, "little")
    crashes = {
        "zip_bomb_64MiB.bin": pack_model(cj, bomb.getvalue()),
        "corrupt_deflate.bin": pack_model(cj, bytes(corrupt)),
        "npy_header_tokenize.bin": pack_model(
            cj, npz({name: b"\x93NUMPY\x01\x00\x10\x00{'descr': '''<f8\n"})
        ),
        "npy_header_garbage.bin": pack_model(cj, bytes(stored)),
        "compression_99.bin": pack_model(cj, bytes(aes)),
        "json_nested.bin": pack_model(b"[" * 50_000 + b"]" * 50_000, cnpz),
        "json_huge_int.bin": pack_model(b'{"format": ' + b"9" * 5000 + b"}", cnpz),
    }
    return seeds, crashes


def cli() -> tuple[dict[str, bytes], dict[str, bytes]]:
    def argv(*a: str) -> bytes:
        return "\0".join(a).encode()

    seeds = {
        "retarget.txt": argv(
            "retarget",
            "in.bvh",
            "--source",
            "office",
            "--target",
            "drafting",
            "-o",
            "out.bvh",
            "--glb",
            "o.glb",
            "--bvh-scale",
            "0.056444",
        ),  # fmt: skip
        "synth.txt": argv(
            "synth",
            "--scene",
            "office",
            "--kind",
            "leaning_back,typing",
            "--frames",
            "30",
            "-o",
            "x.bvh",
        ),  # fmt: skip
        "demo.txt": argv("demo", "--out", "d", "--frames", "40", "--seed", "3"),
        "train.txt": argv("train", "--out", "m", "--seed", "1"),
        "dataset.txt": argv("dataset", "--out", "d", "--per-combination", "2"),
    }
    crashes = {
        "frames_negative.txt": argv("demo", "--frames", "-5"),
        "kind_empty_entry.txt": argv(
            "synth", "--scene", "office", "--kind", "typing,,writing", "-o", "x.bvh"
        ),
        "target_bundled.txt": argv(
            "retarget", "in.bvh", "--source", "office", "--target", "drafting", "-o", "o.bvh"
        ),
        "output_missing_folder.txt": argv(
            "retarget", "in.bvh", "--source", "office", "--target", "drafting", "-o", "no/o.bvh"
        ),
        "scene_name_too_long.txt": argv(
            "retarget",
            "in.bvh",
            "--source",
            "office",
            "--target",
            "drafting" + "\ufffd" * 84,
            "-o",
            "o.bvh",
        ),  # fmt: skip
        "fps_nan.txt": argv(
            "synth", "--scene", "office", "--kind", "typing", "--fps", "nan", "-o", "x.bvh"
        ),
    }
    return seeds, crashes


MAKERS = {"bvh": bvh, "scene": scene, "mesh": mesh, "model": model, "cli": cli}


def main() -> None:
    for target, make in MAKERS.items():
        seeds, crashes = make()
        for kind, files in (("corpus", seeds), ("crashes", crashes)):
            d = HERE / kind / target
            shutil.rmtree(d, ignore_errors=True)
            d.mkdir(parents=True)
            for name, data in files.items():
                (d / name).write_bytes(data)
        print(f"{target}: {len(seeds)} seeds, {len(crashes)} regression inputs")


if __name__ == "__main__":
    main()
