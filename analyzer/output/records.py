"""The JSON-lines records: one contract for jsonl, json, csv and -Y.

Key order is part of the contract (golden files diff it); see README "JSON lines".
"""
from __future__ import annotations

from typing import Any

from analyzer.model import Decoded, Event, Finding, Junk


def seconds(t_ns: int | None) -> float | None:
    return None if t_ns is None else t_ns / 1e9


def body(d: Decoded) -> dict[str, Any]:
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


def analysis(ev: Event) -> dict[str, Any]:
    """What pairing and the rules added: the same keys on every frame."""
    return {
        "request_in": ev.request_in,
        "response_in": ev.response_in,
        "latency_s": seconds(ev.latency_ns),
        "latency_s_lo": seconds(ev.latency_lo_ns),
        "latency_s_hi": seconds(ev.latency_hi_ns),
        "interval_s": seconds(ev.interval_ns),
        "interval_s_lo": seconds(ev.interval_lo_ns),
        "interval_s_hi": seconds(ev.interval_hi_ns),
        "findings": [f.rule for f in ev.findings],
    }


def junk_record(j: Junk) -> dict[str, Any]:
    return {
        "type": "junk",
        "n": j.n,
        "t": seconds(j.t_ns),
        "t_end": seconds(j.t_end_ns),
        "channel": j.channel,
        "length": len(j.raw),
        "raw": j.raw.hex(),
        "reason": j.reason,
    }


def record(ev: Event) -> dict[str, Any]:
    item = ev.item
    if isinstance(item, Junk):
        return {**junk_record(item), "findings": [f.rule for f in ev.findings]}
    f = item.frame
    return {"type": "frame", "n": f.n, "t": seconds(f.t_ns), "t_lo": seconds(f.t_lo_ns), "t_hi": seconds(f.t_hi_ns),
            "t_end": seconds(f.t_end_ns), "t_end_lo": seconds(f.end_lo_ns), "t_end_hi": seconds(f.end_hi_ns),
            "channel": f.channel, **body(item), **analysis(ev)}


# Never printed: what the display filter's view of a record adds to it.
SEVERITY = "finding.severity"


def filter_record(ev: Event) -> dict[str, Any]:
    """`record(ev)` for the display filter: with its findings' severities, as --rule left them."""
    rec = record(ev)
    rec[SEVERITY] = [f.severity for f in ev.findings]
    return rec


def finding_record(f: Finding) -> dict[str, Any]:
    return {"type": "finding", "rule": f.rule, "severity": f.severity, "frames": list(f.frames),
            "message": f.message, "section": f.section}
