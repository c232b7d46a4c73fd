"""Human-readable renderings of one decoded frame: the list line's summary, the
field tree (-V) and the hex with field boundaries (-x). Shared by text and TUI."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from analyzer.model import Decoded, Junk
from dissectors import header_length
from dissectors.envelope import checksum
from dissectors.fields import ENVELOPE, FIELDS, Field, value_field
from dissectors.fields import spans as layout_spans


def plural(n: int, word: str) -> str:
    """`1 frame`, `2 frames`: a count as it is said."""
    return f"{n} {word}{'' if n == 1 else 's'}"


def field_value(f: Field, value: Any, units: dict[str, Any]) -> str:
    """A raw value as its field's metadata shows it: converted, named, or with its unit."""
    q = f.quantity
    if q is not None:
        conv = units.get(f.name + q.suffix)
        return f"{q.fmt % conv}{q.symbol}" if conv is not None else f"{value}{f.unit}"
    if f.name_key is not None:
        return str(units.get(f.name_key, value))
    if f.bits:
        flags = units.get("status_flags")
        return ",".join(flags) if flags else "ok"
    if isinstance(value, str):  # bytes, as hex: the first few
        return value if len(value) <= 16 else f"{value[:16]}... ({len(value) // 2} bytes)"
    return f"{value}{f.unit}"


def data_value(fields: dict[str, Any], units: dict[str, Any]) -> str:
    f = value_field(fields["data_id"])
    value = fields["value"]
    if f.name_key == "baud":
        if "baud" in units:
            return f"{units['baud']} baud" if units["baud"] else f"code {value}"
        return str(value)
    if f.bits and "status_flags" not in units:
        return str(value)
    return field_value(f, value, units)


def _fields(fields: dict[str, Any], units: dict[str, Any], table: Mapping[str, Field] = FIELDS) -> str:
    if units.get("no_data"):
        # ERRATA: the vendor SDK's "no data" marker, not a position.
        fields = {k: v for k, v in fields.items() if k not in ("position", "turns")}
    parts = []
    for name, value in fields.items():
        if name in ("servo_id", "data_id", "records", "cmd", "length", "count") or (
                name == "value" and "data_id" in fields):
            continue
        parts.append(f"{name}={field_value(table.get(name) or FIELDS[name], value, units)}")
        if name == "method" and "clockwise" in units:
            parts.append("clockwise" if units["clockwise"] else "counterclockwise")
    if "data_id" in fields:
        head = f"{units.get('data_name', fields['data_id'])}"
        parts.insert(0, f"{head}={data_value(fields, units)}" if "value" in fields else head)
    text = " ".join(parts)
    return f"no data ({text})" if units.get("no_data") else text


def summary(item: Decoded | Junk) -> str:
    if isinstance(item, Junk):
        shown = item.raw[:16].hex(" ")
        more = " ..." if len(item.raw) > 16 else ""
        return f"{plural(len(item.raw), 'byte')} {item.reason}: {shown}{more}"
    fields, units = item.fields, item.units
    if item.name != "sync" or "cmd" not in fields:
        return _fields(fields, units, _table(item))
    # A sync names its inner command, even when its records did not parse.
    inner = _command_name(fields["cmd"])
    count = f" x{fields['count']}" if "count" in fields else ""
    recs = "; ".join(
        f"[{r.get('servo_id', '?')}] {_fields(r, u)}".rstrip() if isinstance(r, dict) else f"[?] {r}"
        for r, u in zip(fields.get("records", ()), units.get("records", ()), strict=False)
    )
    return f"{inner}{count}: {recs}" if recs else f"{inner}{count}"


def _command_name(cmd_id: int) -> str:
    return str(ENVELOPE["cmd_id"].named(cmd_id))  # every command id has a name, or its hex


def _table(d: Decoded) -> Mapping[str, Field]:
    """The layout's own meanings of its fields' names, over FIELDS."""
    return d.spec.fields or FIELDS if d.spec is not None else FIELDS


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
    if d.spec is None:
        return [(start, end, "content")]
    return layout_spans(d.spec.slots, d.fields, start, end)


def tree(d: Decoded) -> list[str]:
    f, spec = d.frame, d.spec
    title = f'"{spec.title}", section {spec.section}' if spec else "not in the document"
    lines = [f"Frame {f.n}: {len(f.raw)} bytes, {f.kind} {d.name}"
             + (f" (0x{f.cmd_id:02x})" if f.cmd_id is not None else "")
             + (f", servo {d.servo}" if d.servo is not None else "")]
    lines.append(f"    Header: {f.raw[:2].hex(' ')} ({f.kind})")
    if f.cmd_id is not None:
        lines.append(f"    Command ID: 0x{f.cmd_id:02x} {d.name} ({title})")
    if f.length is not None:
        lines.append(f"    Length: {f.length}")
    lines += _tree_fields(d.fields, d.units, "    ", _table(d))
    if not f.truncated:
        state = "correct" if f.checksum_ok else f"incorrect, should be 0x{checksum(f.raw[:-1]):02x}"
        lines.append(f"    Checksum: 0x{f.raw[-1]:02x} [{state}]")
    for m in marks(d):
        lines.append(f"    [{m}]")
    return lines


def _tree_fields(fields: dict[str, Any], units: dict[str, Any], indent: str,
                 table: Mapping[str, Field] = FIELDS) -> list[str]:
    lines = []
    for name, value in fields.items():
        if name == "records" and isinstance(value, list):
            for i, (rec, u) in enumerate(zip(value, units.get("records", [{}] * len(value)), strict=False)):
                lines.append(f"{indent}Record {i + 1}:")
                lines += _tree_fields(rec, u, indent + "    ") if isinstance(rec, dict) else [
                    f"{indent}    {rec}"]
            continue
        shown = str(value) if isinstance(value, str) else field_value(table.get(name) or FIELDS[name], value, units)
        if name == "method" and "clockwise" in units:
            shown += ", clockwise" if units["clockwise"] else ", counterclockwise"
        elif name == "cmd" and "records" in fields:
            shown = _command_name(value)
        elif name in ("position", "turns") and units.get("no_data"):
            shown = "no data"
        extra = f" ({shown})" if shown != str(value) else ""
        if name == "data_id" and "data_name" in units:
            extra = f" ({units['data_name']})"
        if name == "value" and "data_id" in fields:
            shown = data_value(fields, units)
            extra = f" ({shown})" if shown != str(value) else ""
        lines.append(f"{indent}{name}: {value}{extra}")
    return lines


HEX_BYTES = 8  # bytes a hex line shows: longer fields go on, unlabelled, on the next lines


def hexdump(item: Decoded | Junk) -> list[str]:
    """The bytes, one field a line (a junk run is one field, named by its reason)."""
    raw = item.raw if isinstance(item, Junk) else item.frame.raw
    parts = [(0, len(raw), item.reason)] if isinstance(item, Junk) else spans(item)
    width = 3 * HEX_BYTES
    return [f"    {at:04x}  {raw[at:min(at + HEX_BYTES, b)].hex(' '):<{width}} {name if at == a else ''}".rstrip()
            for a, b, name in parts for at in range(a, b, HEX_BYTES)]
