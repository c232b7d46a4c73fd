"""JSON lines, a JSON array, and CSV: the machine-readable sinks."""
from __future__ import annotations

import csv
import json
from typing import TextIO

from analyzer.model import Decoded, Junk

from .records import body, junk_record, record
from .summary import summary

_dumps = json.JSONEncoder(ensure_ascii=False, separators=(", ", ": ")).encode


_tail_cache: dict[bytes, str] = {}  # raw -> serialised body: a frame's bytes decide it


def _t(t_ns: int | None) -> str:
    return "null" if t_ns is None else repr(t_ns / 1e9)


def frame_line(d: Decoded) -> str:
    """`record(d)` as JSON, with the byte-determined part serialised once per distinct frame."""
    f = d.frame
    tail = None if f.truncated else _tail_cache.get(f.raw)
    if tail is None:
        tail = _dumps(body(d))[1:]
        if not f.truncated:
            if len(_tail_cache) >= 8192:
                _tail_cache.clear()
            _tail_cache[f.raw] = tail
    return f'{{"type": "frame", "n": {f.n}, "t": {_t(f.t_ns)}, "t_end": {_t(f.t_end_ns)}, {tail}'


def line(item: Decoded | Junk) -> str:
    return frame_line(item) if isinstance(item, Decoded) else _dumps(junk_record(item))


class JsonlSink:
    def __init__(self, out: TextIO):
        self.out = out

    def write(self, item: Decoded | Junk) -> None:
        self.out.write(line(item) + "\n")

    def close(self) -> None:
        pass


class JsonSink:
    """One JSON array, written as it goes so a long capture never sits in memory."""

    def __init__(self, out: TextIO):
        self.out = out
        self.first = True
        out.write("[")

    def write(self, item: Decoded | Junk) -> None:
        self.out.write(("\n" if self.first else ",\n") + line(item))
        self.first = False

    def close(self) -> None:
        self.out.write("\n]\n" if not self.first else "]\n")


CSV_COLUMNS = ("n", "type", "t", "t_end", "dir", "cmd_id", "cmd", "servo", "length",
               "checksum_ok", "raw", "info")


class CsvSink:
    def __init__(self, out: TextIO):
        self.writer = csv.writer(out, lineterminator="\n")
        self.writer.writerow(CSV_COLUMNS)

    def write(self, item: Decoded | Junk) -> None:
        rec = record(item)
        rec["info"] = summary(item)
        self.writer.writerow(["" if rec.get(c) is None else rec.get(c) for c in CSV_COLUMNS])

    def close(self) -> None:
        pass
