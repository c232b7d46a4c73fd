"""`decode -T fields -e NAME ...`: one line a record, the named values in columns, as tshark's fields output.

A column is any display-filter name, looked up as the filter looks it up
(a top-level key, else a field, else a unit); a record test (`junk`,
`finding`, ...) and a boolean are 1 or 0; `t` and `t_end` are seconds with 9
decimals. A missing value is an empty column; a list's items are joined with
commas.
"""
from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any, TextIO

from analyzer.filters import MISSING, RECORD_TESTS, Record, getter
from analyzer.model import Decoded, Event

from .records import filter_record

# tshark's -E separator= spellings for tab and space.
_SEPARATORS = {"/t": "\t", "/s": " "}
_QUOTES = {"d": '"', "s": "'", "n": ""}


class FieldsSink:
    def __init__(self, out: TextIO, names: list[str], *, separator: str = "\t", header: bool = False,
                 quote: str = "n"):
        self.out = out
        self.getters = [_column(n) for n in names]
        self.separator = _SEPARATORS.get(separator, separator)
        self.quote = _QUOTES[quote]
        if header:
            out.write(self.separator.join(names) + "\n")

    def write(self, ev: Event) -> None:
        r = filter_record(ev)
        q = self.quote
        # A quote inside a quoted value is doubled, as the csv module (and a spreadsheet) reads it.
        texts = (_text(get(r, ev)) for get in self.getters)
        self.out.write(self.separator.join(f"{q}{t.replace(q, q + q) if q else t}{q}" for t in texts) + "\n")

    def close(self) -> None:
        pass


def _epoch(t_ns: int | None) -> str | None:
    """Seconds with 9 fixed decimals, exact from the ns, as tshark prints frame.time_epoch."""
    if t_ns is None:
        return None
    sign, t_ns = ("-", -t_ns) if t_ns < 0 else ("", t_ns)
    return f"{sign}{t_ns // 10**9}.{t_ns % 10**9:09d}"


def _item_time(ev: Event, end: bool) -> str | None:
    item = ev.item
    rec = item.frame if isinstance(item, Decoded) else item
    return _epoch(rec.t_end_ns if end else rec.t_ns)


Column = Callable[[Record, Event], Any]
_TIMES: dict[str, Column] = {"t": lambda r, ev: _item_time(ev, False), "t_end": lambda r, ev: _item_time(ev, True)}


def _column(name: str) -> Column:
    """A time, a record test as 1 or 0, else the filter's value of that name."""
    if name in _TIMES:
        return _TIMES[name]
    if name in RECORD_TESTS:
        test = RECORD_TESTS[name]
        return lambda r, ev: int(test(r))
    get = getter(name)
    return lambda r, ev: get(r)


def _text(value: object) -> str:
    if value is MISSING or value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, list):
        return ",".join(_text(v) if not isinstance(v, (dict, list)) else json.dumps(v) for v in value)
    if isinstance(value, dict):
        return json.dumps(value, ensure_ascii=False)
    return str(value)


def options(pairs: list[str]) -> dict[str, Any]:
    """tshark's -E name=value options that apply here: separator, header (y|n), quote (d|s|n). ValueError if bad."""
    out: dict[str, Any] = {}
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
