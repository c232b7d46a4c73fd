"""`decode -T fields -e NAME ...`: one line a record, the named values in columns, as tshark's fields output.

A column is any display-filter name, looked up as the filter looks it up
(a top-level key, else a field, else a unit); a record test (`junk`,
`finding`, ...) and a boolean are 1 or 0. A missing value is an empty column; a list's items
are joined with commas.
"""
from __future__ import annotations

import json
from typing import TextIO

from analyzer.filters import _MISSING, RECORD_TESTS, _getter
from analyzer.model import Event

from .records import filter_record

# tshark's -E separator= spellings for tab and space.
_SEPARATORS = {"/t": "\t", "/s": " "}
_QUOTES = {"d": '"', "s": "'", "n": ""}


class FieldsSink:
    def __init__(self, out: TextIO, names: list[str], *, separator: str = "\t", header: bool = False,
                 quote: str = "n"):
        self.out = out
        self.getters = [(lambda r, t=RECORD_TESTS[n]: int(t(r))) if n in RECORD_TESTS else _getter(n) for n in names]
        self.separator = _SEPARATORS.get(separator, separator)
        self.quote = _QUOTES[quote]
        if header:
            out.write(self.separator.join(names) + "\n")

    def write(self, ev: Event) -> None:
        r = filter_record(ev)
        q = self.quote
        self.out.write(self.separator.join(f"{q}{_text(get(r))}{q}" for get in self.getters) + "\n")

    def close(self) -> None:
        pass


def _text(value) -> str:
    if value is _MISSING or value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, list):
        return ",".join(_text(v) if not isinstance(v, (dict, list)) else json.dumps(v) for v in value)
    if isinstance(value, dict):
        return json.dumps(value, ensure_ascii=False)
    return str(value)


def options(pairs: list[str]) -> dict:
    """tshark's -E name=value options that apply here: separator, header (y|n), quote (d|s|n). ValueError if bad."""
    out: dict = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        if not sep or name not in ("separator", "header", "quote"):
            raise ValueError(f"-E {pair!r}: expected separator=C, header=y|n or quote=d|s|n")
        if name == "header":
            if value not in ("y", "n"):
                raise ValueError(f"-E {pair!r}: header is y or n")
            out["header"] = value == "y"
        elif name == "quote":
            if value not in _QUOTES:
                raise ValueError(f"-E {pair!r}: quote is d, s or n")
            out["quote"] = value
        else:
            if not value:
                raise ValueError(f"-E {pair!r}: the separator is empty")
            out["separator"] = value
    return out
