"""Human-readable renderings of one decoded frame: the list line's summary, the
field tree (-V) and the hex with field boundaries (-x). Shared by text and TUI."""
from __future__ import annotations

from construct import ConstructError

from analyzer.model import Decoded, Junk
from dissectors import header_length, lookup
from dissectors.syncasync import SYNC_INNER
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


def plural(n: int, word: str) -> str:
    """`1 frame`, `2 frames`: a count as it is said."""
    return f"{n} {word}{'' if n == 1 else 's'}"


def _value(name: str, value, units: dict, documented: bool = True) -> str:
    if name in _CONVERTED:
        key, suffix, fmt = _CONVERTED[name]
        conv = units.get(key)
        return f"{fmt.format(conv)}{suffix}" if conv is not None else str(value)
    if name in _NAMED:
        return str(units.get(_NAMED[name], value))
    if name == "status":
        flags = units.get("status_flags")
        return ",".join(flags) if flags else "ok"
    if isinstance(value, str):  # bytes, as hex: the first few
        return value if len(value) <= 16 else f"{value[:16]}... ({len(value) // 2} bytes)"
    # The vendor commands' units are not published (board_power's power is one byte, not mW).
    return f"{value}{_UNITS.get(name, '') if documented else ''}"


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


def _fields(fields: dict, units: dict, documented: bool = True) -> str:
    if units.get("no_data"):
        # ERRATA: the vendor SDK's "no data" marker, not a position.
        fields = {k: v for k, v in fields.items() if k not in ("position", "turns")}
    parts = []
    for name, value in fields.items():
        if name in ("servo_id", "data_id", "records", "cmd", "length", "count") or (
                name == "value" and "data_id" in fields):
            continue
        parts.append(f"{name}={_value(name, value, units, documented)}")
        if name == "method" and "clockwise" in units:
            parts.append("clockwise" if units["clockwise"] else "counterclockwise")
    if "data_id" in fields:
        head = f"{units.get('data_name', fields['data_id'])}"
        parts.insert(0, f"{head}={_data_value(fields, units)}" if "value" in fields else head)
    text = " ".join(parts)
    return f"no data ({text})" if units.get("no_data") else text


def summary(item: Decoded | Junk) -> str:
    if isinstance(item, Junk):
        shown = item.raw[:16].hex(" ")
        more = " ..." if len(item.raw) > 16 else ""
        return f"{plural(len(item.raw), 'byte')} {item.reason}: {shown}{more}"
    fields, units = item.fields, item.units
    if item.name != "sync" or "cmd" not in fields:
        return _fields(fields, units, item.documented)
    # A sync names its inner command, even when its records did not parse.
    inner = _command_name(fields["cmd"])
    count = f" x{fields['count']}" if "count" in fields else ""
    recs = "; ".join(
        f"[{r.get('servo_id', '?')}] {_fields(r, u)}".rstrip() if isinstance(r, dict) else f"[?] {r}"
        for r, u in zip(fields.get("records", ()), units.get("records", ()))
    )
    return f"{inner}{count}: {recs}" if recs else f"{inner}{count}"


def _command_name(cmd_id: int) -> str:
    spec = lookup("command", cmd_id)
    return spec.name if spec else f"0x{cmd_id:02x}"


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
    spec = d.spec
    if spec is None:
        return [(start, end, "content")]
    return _layout_spans(spec.struct, d.fields, start, end, "")


def _layout_spans(layout, fields: dict, start: int, end: int, prefix: str) -> list[tuple[int, int, str]]:
    """The spans of `fields` as `layout` lays them out from `start`; what is left is named after the
    field it should hold, or `extra` past the layout's end."""
    out, pos, rest = [], start, "extra"
    for sc in getattr(layout, "subcons", ()):
        if sc.name == "records" and isinstance(fields.get("records"), list):
            # Each sync record is `length` bytes, laid out as its inner command (18.3).
            inner = SYNC_INNER.get(fields["cmd"])
            for i, rec in enumerate(fields["records"]):
                rec_end = min(pos + fields["length"], end)
                label = f"{prefix}record {i + 1}"
                out += (_layout_spans(inner, rec, pos, rec_end, label + " ") if inner and isinstance(rec, dict)
                        else [(pos, rec_end, label)])
                pos = rec_end
            continue
        try:
            size = sc.sizeof()
        except ConstructError:
            size = end - pos  # sized by the content (a data value, opaque bytes): the rest
        if sc.name not in fields or pos + size > end:
            rest = sc.name
            break
        out.append((pos, pos + size, prefix + sc.name))
        pos += size
    if pos < end:
        out.append((pos, end, prefix + rest))
    return out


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
    lines += _tree_fields(d.fields, d.units, "    ", d.documented)
    if not f.truncated:
        state = "correct" if f.checksum_ok else f"incorrect, should be 0x{sum(f.raw[:-1]) & 0xFF:02x}"
        lines.append(f"    Checksum: 0x{f.raw[-1]:02x} [{state}]")
    for m in marks(d):
        lines.append(f"    [{m}]")
    return lines


def _tree_fields(fields: dict, units: dict, indent: str, documented: bool = True) -> list[str]:
    lines = []
    for name, value in fields.items():
        if name == "records" and isinstance(value, list):
            for i, (rec, u) in enumerate(zip(value, units.get("records", [{}] * len(value)))):
                lines.append(f"{indent}Record {i + 1}:")
                lines += _tree_fields(rec, u, indent + "    ") if isinstance(rec, dict) else [
                    f"{indent}    {rec}"]
            continue
        shown = str(value) if isinstance(value, str) else _value(name, value, units, documented)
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
            shown = _data_value(fields, units)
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
