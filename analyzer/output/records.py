"""The JSON-lines record of a frame or junk run: one contract for jsonl, json, csv and -Y.

Key order is part of the contract (golden files diff it); see README "JSON lines".
"""
from __future__ import annotations

from analyzer.model import Decoded, Junk


def seconds(t_ns: int | None) -> float | None:
    return None if t_ns is None else t_ns / 1e9


def body(d: Decoded) -> dict:
    """Everything about a frame that follows from its bytes alone."""
    f = d.frame
    return {
        "dir": f.kind,
        "cmd_id": f.cmd_id,
        "cmd": d.name,
        "servo": d.servo,
        "length": f.length,
        "raw": f.raw.hex(),
        "checksum_ok": f.checksum_ok,
        "truncated": f.truncated,
        "malformed": d.malformed,
        "documented": d.documented,
        "fields": d.fields,
        "units": d.units,
    }


def frame_record(d: Decoded) -> dict:
    f = d.frame
    return {"type": "frame", "n": f.n, "t": seconds(f.t_ns), "t_end": seconds(f.t_end_ns), **body(d)}


def junk_record(j: Junk) -> dict:
    return {
        "type": "junk",
        "n": j.n,
        "t": seconds(j.t_ns),
        "t_end": seconds(j.t_end_ns),
        "length": len(j.raw),
        "raw": j.raw.hex(),
        "reason": j.reason,
    }


def record(item: Decoded | Junk) -> dict:
    return frame_record(item) if isinstance(item, Decoded) else junk_record(item)
