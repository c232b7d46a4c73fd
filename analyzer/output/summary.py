"""Human-readable renderings of one decoded frame: the list line's summary, the
field tree (-V) and the hex with field boundaries (-x). Shared by text and TUI."""
from __future__ import annotations

import struct

from analyzer.model import Decoded, Junk
from dissectors import header_length, lookup
from dissectors.units import DATA_IDS

# Raw fields shown with their document unit when no conversion applies.
_UNITS = {"time": "ms", "accel": "ms", "decel": "ms", "power": "mW", "current": "mA"}
# field -> (unit key, suffix, format) for values shown converted.
_CONVERTED = {
    "position": ("position_deg", "°", "{:.1f}"),
    "speed": ("speed_deg_s", "°/s", "{:g}"),
    "voltage": ("voltage_v", "V", "{:.3f}"),
    "temperature": ("temperature_c", "°C", "{:.1f}"),
}
_NAMED = {"mode": "mode_name", "action": "action_name", "result": "result_name", "method": "method_name"}
_DATA_UNIT = {"mV": "mV", "mA": "mA", "mW": "mW", "ms": "ms"}


def _value(name: str, value, units: dict) -> str:
    if name in _CONVERTED:
        key, suffix, fmt = _CONVERTED[name]
        conv = units.get(key)
        return f"{fmt.format(conv)}{suffix}" if conv is not None else str(value)
    if name in _NAMED:
        return str(units.get(_NAMED[name], value))
    if name == "status":
        flags = units.get("status_flags")
        return ",".join(flags) if flags else "ok"
    return f"{value}{_UNITS.get(name, '')}"


def _data_value(fields: dict, units: dict) -> str:
    info = DATA_IDS.get(fields["data_id"])
    value = fields["value"]
    for key, suffix, fmt in (("value_v", "V", "{:.3f}"), ("value_c", "°C", "{:.1f}"),
                             ("value_deg", "°", "{:.1f}")):
        if units.get(key) is not None:
            return fmt.format(units[key]) + suffix
    if "baud" in units:
        return f"{units['baud']} baud" if units["baud"] else f"code {value}"
    if "status_flags" in units:
        return ",".join(units["status_flags"]) or "ok"
    return f"{value}{_DATA_UNIT.get(info.unit, '') if info else ''}"


def _fields(fields: dict, units: dict) -> str:
    parts = []
    for name, value in fields.items():
        if name in ("servo_id", "data_id", "value", "records", "cmd", "length", "count"):
            continue
        parts.append(f"{name}={_value(name, value, units)}")
    if "data_id" in fields:
        head = f"{units.get('data_name', fields['data_id'])}"
        parts.insert(0, f"{head}={_data_value(fields, units)}" if "value" in fields else head)
    return " ".join(parts)


def summary(item: Decoded | Junk) -> str:
    if isinstance(item, Junk):
        shown = item.raw[:16].hex(" ")
        more = " ..." if len(item.raw) > 16 else ""
        return f"{len(item.raw)} byte{'s' if len(item.raw) != 1 else ''} {item.reason}: {shown}{more}"
    fields, units = item.fields, item.units
    text = _fields(fields, units)
    if "records" in fields and isinstance(fields.get("records"), list):
        spec = lookup("command", fields["cmd"])
        inner = spec.name if spec else f"0x{fields['cmd']:02x}"
        recs = "; ".join(
            f"[{r.get('servo_id', '?')}] {_fields(r, u)}".rstrip() if isinstance(r, dict) else f"[?] {r}"
            for r, u in zip(fields["records"], units.get("records", []))
        )
        text = f"{inner} x{fields['count']}: {recs}"
    return text


def marks(d: Decoded) -> list[str]:
    f = d.frame
    out = []
    if f.truncated:
        out.append("truncated")
    elif f.checksum_ok is False:
        out.append("bad checksum")
    if d.name == "unknown" and f.cmd_id is not None:
        out.append(f"unknown command 0x{f.cmd_id:02x}")
    elif not d.documented:
        out.append("undocumented")
    if d.malformed and d.malformed not in ("truncated", "unknown command"):
        out.append(f"malformed: {d.malformed}")
    return out


# -- field boundaries, for -V and -x --------------------------------------
def spans(d: Decoded) -> list[tuple[int, int, str]]:
    """(start, end, name) byte ranges of the frame's parts, in order."""
    f = d.frame
    raw = f.raw
    out = [(0, min(2, len(raw)), "header")]
    if len(raw) > 2:
        out.append((2, 3, "cmd_id"))
    if len(raw) > 3:
        head = min(header_length(f), len(raw))
        out.append((3, head, "length"))
        end = len(raw) if f.truncated else len(raw) - 1
        out += _content_spans(d, head, end)
        if not f.truncated:
            out.append((len(raw) - 1, len(raw), "checksum"))
    return out


def _content_spans(d: Decoded, start: int, end: int) -> list[tuple[int, int, str]]:
    if start >= end:
        return []
    spec = lookup(d.frame.kind, d.frame.cmd_id) if d.frame.cmd_id is not None else None
    if spec is None or spec.flat is None:
        return [(start, end, "content")]
    out, pos = [], start
    st, names = spec.flat
    for code, name in zip(st.format[1:], names):
        size = struct.calcsize("<" + code)
        if pos + size > end:
            break
        out.append((pos, pos + size, name))
        pos += size
    if pos < end:
        out.append((pos, end, "extra"))
    return out


def tree(d: Decoded) -> list[str]:
    f = d.frame
    spec = lookup(f.kind, f.cmd_id) if f.cmd_id is not None else None
    title = f'"{spec.title}", section {spec.section}' if spec else "not in the document"
    lines = [f"Frame {f.n}: {len(f.raw)} bytes, {f.kind} {d.name}"
             + (f" (0x{f.cmd_id:02x})" if f.cmd_id is not None else "")
             + (f", servo {d.servo}" if d.servo is not None else "")]
    lines.append(f"    Header: {f.raw[:2].hex(' ')} ({f.kind})")
    if f.cmd_id is not None:
        lines.append(f"    Command ID: 0x{f.cmd_id:02x} {d.name} ({title})")
    if f.length is not None:
        lines.append(f"    Length: {f.length}")
    lines += _tree_fields(d.fields, d.units, "    ")
    if not f.truncated:
        state = "correct" if f.checksum_ok else f"incorrect, should be 0x{sum(f.raw[:-1]) & 0xFF:02x}"
        lines.append(f"    Checksum: 0x{f.raw[-1]:02x} [{state}]")
    for m in marks(d):
        lines.append(f"    [{m}]")
    return lines


def _tree_fields(fields: dict, units: dict, indent: str) -> list[str]:
    lines = []
    for name, value in fields.items():
        if name == "records" and isinstance(value, list):
            for i, (rec, u) in enumerate(zip(value, units.get("records", [{}] * len(value)))):
                lines.append(f"{indent}Record {i + 1}:")
                lines += _tree_fields(rec, u, indent + "    ") if isinstance(rec, dict) else [
                    f"{indent}    {rec}"]
            continue
        shown = _value(name, value, units)
        extra = f" ({shown})" if shown != str(value) else ""
        if name == "data_id" and "data_name" in units:
            extra = f" ({units['data_name']})"
        if name == "value" and "data_id" in fields:
            shown = _data_value(fields, units)
            extra = f" ({shown})" if shown != str(value) else ""
        lines.append(f"{indent}{name}: {value}{extra}")
    return lines


def hexdump(d: Decoded) -> list[str]:
    raw = d.frame.raw
    return [f"    {a:04x}  {raw[a:b].hex(' '):<24} {name}" for a, b, name in spans(d)]
