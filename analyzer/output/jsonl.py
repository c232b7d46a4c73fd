"""JSON lines, a JSON array, and CSV: the machine-readable sinks.

Each takes Events; a frame's findings follow it as `type: finding` records.
"""
from __future__ import annotations

import csv
import json
from typing import Any, TextIO

from analyzer.model import Decoded, Event
from dissectors import Spec

from .records import body, finding_record, record
from .summary import summary

_dumps = json.JSONEncoder(ensure_ascii=False, separators=(", ", ": ")).encode

# raw -> the serialised body without its closing brace: a frame's bytes decide it.
_tail_cache: dict[bytes, str] = {}


def _t(t_ns: int | None) -> str:
    return "null" if t_ns is None else repr(t_ns / 1e9)


# Spec -> (its keys up to "servo", its fields as a %-template): a flat layout's fields are a row of
# integers, so its line is filled in rather than serialised key by key (the same bytes as _dumps).
_layouts: dict[Spec, tuple[str, str]] = {}
_JSON = {None: "null", True: "true", False: "false"}


def _layout(spec: Spec) -> tuple[str, str]:
    got = _layouts.get(spec)
    if got is None:
        assert spec.flat is not None  # only flat layouts are filled in; once per layout
        head = _dumps({"dir": spec.kind, "cmd_id": spec.cmd_id, "cmd": spec.name})[1:-1]
        row = ", ".join(f"{_dumps(name)}: %d" for name in spec.flat[1])
        got = _layouts[spec] = (head, "{" + row + "}")
    return got


def _tail(d: Decoded) -> str:
    """`body(d)` as JSON, without its braces."""
    f, spec = d.frame, d.spec
    if spec is None or spec.flat is None or d.malformed is not None or f.truncated or f.kind != spec.kind:
        return _dumps(body(d))[1:-1]
    head, row = _layout(spec)
    servo = "null" if d.servo is None else d.servo
    return (f'{head}, "servo": {servo}, "length": {f.length}, "raw": "{f.raw.hex()}", '
            f'"checksum_ok": {_JSON[f.checksum_ok]}, "truncated": false, "malformed": null, '
            f'"documented": {_JSON[d.documented]}, "fields": {row % tuple(d.fields.values())}, '
            f'"units": {_dumps(d.units)}')


def _frame_line(ev: Event, d: Decoded) -> str:
    """`record(ev)` as JSON, with the byte-determined part serialised once per distinct frame."""
    f = d.frame
    tail = None if f.truncated else _tail_cache.get(f.raw)
    if tail is None:
        tail = _tail(d)
        if not f.truncated:
            if len(_tail_cache) >= 8192:
                _tail_cache.clear()
            _tail_cache[f.raw] = tail
    # The analysis keys, as _dumps(analysis(ev)) would write them, without its cost per frame.
    req = "null" if ev.request_in is None else ev.request_in
    resp = "null" if ev.response_in is None else f"[{', '.join(map(str, ev.response_in))}]"
    found = _dumps([x.rule for x in ev.findings]) if ev.findings else "[]"
    return (f'{{"type": "frame", "n": {f.n}, {_bounded("t", f.t_ns, f.t_lo_ns, f.t_hi_ns)}, '
            f'{_bounded("t_end", f.t_end_ns, f.end_lo_ns, f.end_hi_ns)}, '
            f'"channel": {f.channel}, {tail}, "request_in": {req}, "response_in": {resp}, '
            f'{_bounded("latency_s", ev.latency_ns, ev.latency_lo_ns, ev.latency_hi_ns)}, '
            f'{_bounded("interval_s", ev.interval_ns, ev.interval_lo_ns, ev.interval_hi_ns)}, '
            f'"findings": {found}}}')


def _bounded(key: str, value: int | None, lo: int | None, hi: int | None) -> str:
    """`"key": v, "key_lo": lo, "key_hi": hi`, each number written once where they are one (a sample clock's)."""
    v = _t(value)
    return (f'"{key}": {v}, "{key}_lo": {v if lo == value else _t(lo)}, '
            f'"{key}_hi": {v if hi == value else _t(hi)}')


def lines(ev: Event) -> list[str]:
    """The record's line, then one line per finding on it."""
    item = ev.item
    first = _frame_line(ev, item) if isinstance(item, Decoded) else _dumps(record(ev))
    if not ev.findings:
        return [first]
    return [first, *(_dumps(finding_record(f)) for f in ev.findings)]


class JsonlSink:
    """Lines written BATCH records at a time (one write per record cost a tenth of a decode);
    `flush` writes what is held, for a live capture's every record, and `close` the rest."""

    BATCH = 256

    def __init__(self, out: TextIO):
        self.out = out
        self._held: list[str] = []

    def write(self, ev: Event) -> None:
        held = self._held
        held.extend(lines(ev))
        if len(held) >= self.BATCH:
            self.flush()

    def flush(self) -> None:
        if self._held:
            text = "\n".join(self._held) + "\n"
            self._held.clear()
            self.out.write(text)

    def close(self) -> None:
        self.flush()


class JsonSink:
    """One JSON array, written as it goes so a long capture never sits in memory."""

    def __init__(self, out: TextIO):
        self.out = out
        self.first = True
        out.write("[")

    def write(self, ev: Event) -> None:
        for line in lines(ev):
            self.out.write(("\n" if self.first else ",\n") + line)
            self.first = False

    def close(self) -> None:
        self.out.write("\n]\n" if not self.first else "]\n")


CSV_COLUMNS = ("n", "type", "t", "t_end", "channel", "dir", "cmd_id", "cmd", "servo", "length",
               "checksum_ok", "raw", "request_in", "response_in", "latency_s", "findings", "info")


def _cell(value: str | int | float | bool | list[Any] | None) -> str | int | float:
    """A JSON value as a CSV cell: null empty, booleans as JSON spells them, lists space-separated."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return " ".join(map(str, value))
    return value


class CsvSink:
    """One row per frame or junk run; findings as a space-separated list of rule ids."""

    def __init__(self, out: TextIO):
        self.writer = csv.writer(out, lineterminator="\n")
        self.writer.writerow(CSV_COLUMNS)

    def write(self, ev: Event) -> None:
        rec = record(ev)
        rec["info"] = summary(ev.item)
        self.writer.writerow([_cell(rec.get(c)) for c in CSV_COLUMNS])

    def close(self) -> None:
        pass
