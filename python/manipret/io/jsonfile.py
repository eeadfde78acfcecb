"""JSON from strangers: size-capped, no unbounded recursion, every failure a ManipretError."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from manipret.errors import InputError

__all__ = ["MAX_JSON_BYTES", "MAX_JSON_DEPTH", "read_json"]

#: JSON files larger than this (bytes) are refused unread.
MAX_JSON_BYTES = 64 * 2**20

#: Arrays and objects nested deeper than this are refused before parsing.
MAX_JSON_DEPTH = 64


_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.S)


def _depth(text: str) -> int:
    """Deepest ``[``/``{`` nesting outside strings (linear, no recursion)."""
    b = np.frombuffer(_STRING.sub("", text).encode("utf-8"), dtype=np.uint8)
    step = np.isin(b, (ord("["), ord("{"))).astype(np.int64) - np.isin(b, (ord("]"), ord("}")))
    return int(np.cumsum(step).max(initial=0))


def read_json(path: Path, error: type[InputError], where: str, what: str = "file") -> Any:
    """The parsed JSON document of ``path``; ``error(f"{where}: …")`` on any problem.

    Refuses files over :data:`MAX_JSON_BYTES`, nesting deeper than :data:`MAX_JSON_DEPTH`,
    text that is not UTF-8, invalid JSON and integers too long for Python to
    convert (all as ``error``, never ``RecursionError`` or a bare ``ValueError``). ``what``
    names the file in "… not found".
    """
    try:
        size = path.stat().st_size
        if size > MAX_JSON_BYTES:
            raise error(
                f"{where}: {size} bytes is more than the {MAX_JSON_BYTES} a JSON file may have"
            )
        text = path.read_bytes().decode("utf-8-sig")
    except FileNotFoundError:
        raise error(f"{where}: {what} not found") from None
    except OSError as e:
        raise error(f"{where}: cannot read the file: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise error(f"{where}: not UTF-8 text: {e}") from None
    if _depth(text) > MAX_JSON_DEPTH:
        raise error(f"{where}: not valid JSON: nested more than {MAX_JSON_DEPTH} deep")

    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise error(f"{where}: not valid JSON (truncated?): {e}") from None
    except (ValueError, RecursionError) as e:  # the int digit limit
        raise error(f"{where}: not valid JSON: {e}") from None
