"""Dissectors: the registry from (kind, cmd_id) to Spec, and frame dissection and building.

Pure: no IO, no clock. `dissect` never raises; what does not fit its layout is
decoded as far as it goes and marked malformed.
"""
from __future__ import annotations

import struct
from collections.abc import Iterator
from typing import Any, cast

from construct import ConstructError, Container, FormatField, ListContainer, Renamed

from analyzer.model import Decoded, Frame

from . import basic, modes, position, syncasync, vendor
from .common import Spec
from .envelope import EXTENDED
from .envelope import envelope as _envelope  # the name `envelope` is the module
from .fields import names
from .ids import Cmd, DataId, StopMode
from .units import UNIT_KEYS

REGISTRY: dict[tuple[str, int], Spec] = {
    (spec.kind, spec.cmd_id): spec
    for module in (basic, position, modes, syncasync, vendor)
    for spec in module.SPECS
}
BY_NAME: dict[str, int] = {spec.name: spec.cmd_id for spec in REGISTRY.values()}
UNKNOWN = "unknown"


def lookup(kind: str, cmd_id: int) -> Spec | None:
    return REGISTRY.get((kind, cmd_id))


def _plain(value: Any) -> Any:
    """construct's containers as plain JSON-ready values; bytes as lowercase hex."""
    if isinstance(value, Container):
        return {k: _plain(v) for k, v in value.items() if not k.startswith("_")}
    if isinstance(value, ListContainer):
        return [_plain(v) for v in value]
    if isinstance(value, bytes):
        return value.hex()
    return value


def _prefix(spec: Spec, content: bytes) -> dict[str, Any]:
    """The leading fixed-size integer fields of a layout that fit in a short or long content."""
    fields: dict[str, Any] = {}
    offset = 0
    for sc in getattr(spec.struct, "subcons", ()):
        inner = sc.subcon if isinstance(sc, Renamed) else None
        if not isinstance(inner, FormatField):
            break
        size = inner.sizeof()
        if offset + size > len(content):
            break
        fields[sc.name] = struct.unpack_from(inner.fmtstr, content, offset)[0]
        offset += size
    return fields


def _wire(value: Any) -> Any:
    """The inverse of `_plain`: lowercase hex back to bytes, inside dicts and lists too."""
    if isinstance(value, dict):
        return {k: _wire(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_wire(v) for v in value]
    if isinstance(value, str):
        return bytes.fromhex(value)
    return value


def parse_content(spec: Spec, content: bytes) -> tuple[dict[str, Any], str | None]:
    """(fields, malformed reason or None) for `content` under `spec`."""
    n = len(content)
    if spec.flat is not None:
        st, names = spec.flat
        if n == st.size:
            return dict(zip(names, st.unpack(content), strict=True)), None
        return _prefix(spec, content), f"length {n}, expected {st.size}"
    try:
        fields = _plain(spec.parser().parse(content, length=n))
    except (ConstructError, ValueError, KeyError, struct.error) as e:
        return _prefix(spec, content), f"content does not parse: {type(e).__name__}"
    if spec.lengths is not None and n not in spec.lengths:
        return fields, f"length {n}, expected one of {sorted(spec.lengths)}"
    if spec.check is not None:
        return fields, spec.check(fields, n)
    return fields, None


# name, servo, fields, units, documented, malformed, spec: a Decoded after its frame
_Dissection = tuple[str, int | None, dict[str, Any], dict[str, Any], bool, str | None, Spec | None]


def _dissect(kind: str, cmd_id: int, content: bytes) -> _Dissection:
    spec = REGISTRY.get((kind, cmd_id))
    if spec is None:
        return UNKNOWN, None, {}, {}, False, "unknown command", None
    fields, malformed = parse_content(spec, content)
    servo = fields.get("servo_id")
    return spec.name, servo, fields, spec.units(fields), spec.documented, malformed, spec


# raw frame -> dissection. A polling master sends the same frames over and over;
# the cached dicts are shared, so consumers must not change them.
_cache: dict[bytes, _Dissection] = {}
_CACHE_SIZE = 8192


def dissect(frame: Frame) -> Decoded:
    if frame.truncated:
        # Cut short, its header may be noise: it is named by its cmd_id, but no fields are read into it.
        spec = None if frame.cmd_id is None else REGISTRY.get((frame.kind, frame.cmd_id))
        name, documented = (UNKNOWN, True) if spec is None else (spec.name, spec.documented)
        return Decoded(frame, name, None, {}, {}, documented, "truncated", spec)
    hit = _cache.get(frame.raw)
    if hit is None:
        if len(_cache) >= _CACHE_SIZE:
            _cache.clear()
        hit = _cache[frame.raw] = _dissect(frame.kind, cast(int, frame.cmd_id), frame.content)  # whole frames have one
    return Decoded(frame, *hit)


_EXTENDED = frozenset(key for key, spec in REGISTRY.items() if spec.extended)


def header_length(frame: Frame) -> int:
    """Bytes before the content: 4, or 6 in the extended length form."""
    raw = frame.raw
    if len(raw) > 3 and raw[3] == EXTENDED and (frame.kind, frame.cmd_id) in _EXTENDED:
        return 6
    return 4


def build(kind: str, cmd: int | str, fields: dict[str, Any] | None = None, /, **kw: Any) -> bytes:
    """A whole frame for `cmd` (id or name) from its fields: the inverse of `dissect`."""
    cmd_id = BY_NAME[cmd] if isinstance(cmd, str) else cmd
    spec = REGISTRY[(kind, cmd_id)]
    values = _wire({**(fields or {}), **kw})
    length = spec.content_length(values) if spec.content_length else None
    content = spec.struct.build(values, length=length)
    return _envelope(kind, cmd_id, content)


# The Python type `dissect` gives a field of each Wireshark type (bytes as hex, records as a list).
_PY_TYPES = {"bytes": str, "none": list}


def layout_fields(spec: Spec) -> Iterator[tuple[str, frozenset[type]]]:
    """(name, value types) of every field of a layout, nested sync records included, from the field table."""
    for name in names(spec.slots):
        yield name, frozenset({_PY_TYPES.get(spec.field(name).type, int)})


def field_names() -> set[str]:
    """Every field and unit name a dissector can produce (for the display filter)."""
    return {name for spec in REGISTRY.values() for name, _ in layout_fields(spec)} | UNIT_KEYS


__all__ = ["BY_NAME", "REGISTRY", "UNKNOWN", "Cmd", "DataId", "Spec", "StopMode", "build", "dissect", "field_names",
           "header_length", "layout_fields", "lookup", "parse_content"]
