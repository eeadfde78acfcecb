"""Model files from strangers: sizes checked against the manifest before decompressing, and
every damaged file a ModelError (issue 11, defects 2 and 4)."""

from __future__ import annotations

import json
import resource
import zipfile

import numpy as np
import pytest
from manipret.errors import ModelError
from manipret.io.models import MAX_ARRAY_BYTES, load_model, save_model


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


@pytest.fixture
def model(tmp_path):
    jpath, npath = save_model(tmp_path / "m", "test", {"w": np.arange(4.0).reshape(2, 2)})
    return jpath, npath


def test_a_zip_bomb_is_refused_before_it_is_decompressed(model, tmp_path):
    # Was: the arrays were decompressed before the manifest was checked.
    jpath, npath = model
    with zipfile.ZipFile(npath, "w", zipfile.ZIP_DEFLATED) as z, z.open("w.npy", "w") as f:
        np.lib.format.write_array_header_1_0(
            f, {"descr": "<f8", "fortran_order": False, "shape": (2, 2)}
        )
        zeros = bytes(2**24)
        for _ in range(24):  # 384 MiB of zeros, about 400 KB compressed
            f.write(zeros)
    assert npath.stat().st_size < 2**21
    before = peak_rss_mib()
    with pytest.raises(
        ModelError, match=r"m\.json: arrays\.w: \d+ bytes in m\.npz, the manifest's"
    ):
        load_model(jpath)
    assert peak_rss_mib() - before < 64


def test_a_manifest_asking_for_huge_arrays_is_refused(model):
    jpath, _ = model
    doc = json.loads(jpath.read_text())
    doc["arrays"]["w"]["shape"] = [2**17, 2**17]  # 128 GiB of float64
    jpath.write_text(json.dumps(doc))
    with pytest.raises(
        ModelError, match=rf"arrays\.w: the arrays add up to more than {MAX_ARRAY_BYTES}"
    ):
        load_model(jpath)


def _corrupt_deflate(npath):
    raw = bytearray(npath.read_bytes())
    with zipfile.ZipFile(npath) as z:
        info = z.infolist()[0]
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)
    for i in range(start + 2, start + 40):
        raw[i] ^= 0x5A
    npath.write_bytes(bytes(raw))


def _rezip(npath, member_bytes, method=zipfile.ZIP_DEFLATED):
    with zipfile.ZipFile(npath, "w", method) as z:
        z.writestr("w.npy", member_bytes)


HEADER = b"\x93NUMPY\x01\x00"


@pytest.mark.parametrize(
    "damage",
    [
        pytest.param(lambda n: _rezip(n, np.arange(4.0).tobytes()), id="no npy magic"),
        pytest.param(
            lambda n: _rezip(n, HEADER + b"\x20\x00{'descr': '<f8', 'fortran_order': Fa"),
            id="npy header truncated",
        ),
        pytest.param(
            lambda n: _rezip(n, HEADER + b"\x10\x00{'descr': '''<f8\n"),
            id="npy header tokenize error",
        ),
        pytest.param(
            lambda n: _rezip(n, HEADER + b"\x10\x00{1: (((((((((\n"), id="npy header garbage"
        ),
        pytest.param(_corrupt_deflate, id="corrupt deflate"),
    ],
)
def test_damaged_npz_raises_model_error(model, damage):
    jpath, npath = model
    save_model(
        jpath.with_suffix(""),
        "test",
        {"w": np.arange(4.0).reshape(2, 2) + 1e-3 * np.arange(4).reshape(2, 2)},
    )
    damage(npath)
    with pytest.raises(ModelError, match=r"m\.(npz|json)"):
        load_model(jpath)


def test_unsupported_compression_is_a_model_error(model):
    jpath, npath = model
    raw = bytearray(npath.read_bytes())
    raw[8:10] = (99).to_bytes(2, "little")  # local header: compression method 99 (AES)
    cd = raw.rfind(b"PK\x01\x02")
    raw[cd + 10 : cd + 12] = (99).to_bytes(2, "little")
    npath.write_bytes(bytes(raw))
    with pytest.raises(ModelError, match=r"m\.npz: cannot read the arrays"):
        load_model(jpath)


@pytest.mark.parametrize(
    "text, match",
    [
        ("[" * 100_000 + "]" * 100_000, "not valid JSON: nested more than"),
        ('{"format": ' + "9" * 5000 + "}", "not valid JSON"),
        ('{"format": NaN}', "field 'format' has the wrong type"),
        (b"\xff\xfe{}", "not UTF-8"),
    ],
)
def test_malformed_json_is_a_model_error(model, text, match):
    jpath, _ = model
    if isinstance(text, bytes):
        jpath.write_bytes(text)
    else:
        jpath.write_text(text)
    with pytest.raises(ModelError, match=r"m\.json: " + match):
        load_model(jpath)
