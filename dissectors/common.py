"""What every dissector shares: the Spec record and the document's field types.

The packet envelope around a layout (header, length, checksum) is envelope.py's.
"""
from __future__ import annotations

import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from construct import Construct, FormatField, Int8ul, Int16sl, Int16ul, Int32sl, Int32ul, Renamed, Struct

from .envelope import MAX_EXTENDED_LENGTH, MAX_SHORT_LENGTH
from .fields import FIELDS, Field, Slot, slots
from .units import derive, deriver

# Field types, by the document's names for them (section 4).
u8, u16, i16, u32, i32 = Int8ul, Int16ul, Int16sl, Int32ul, Int32sl


def _flat(st: Struct) -> tuple[struct.Struct, tuple[str, ...]] | None:
    """A struct.Struct equal to `st` when it is a plain row of fixed integer fields.

    construct's compiled parser builds Containers field by field; for the common
    flat layouts one struct.unpack gives the same values several times faster.
    """
    codes, names = ["<"], []
    for sc in st.subcons:
        inner = sc.subcon if isinstance(sc, Renamed) else None
        if not isinstance(inner, FormatField) or inner.fmtstr[0] != "<":
            return None
        codes.append(inner.fmtstr[1:])
        names.append(sc.name)
    return struct.Struct("".join(codes)), tuple(names)


@dataclass(frozen=True)
class Spec:
    """One side (command or response) of one cmd_id."""

    kind: str  # "command" | "response"
    cmd_id: int
    name: str  # stable snake_case name, e.g. "read_position"
    title: str  # the document's name, e.g. "Read Single-Turn Current Position"
    section: str  # document section, e.g. "9.2"
    struct: Construct
    lengths: frozenset[int] | None  # allowed content lengths; None: any (checked by `check`)
    documented: bool = True
    response: str = "none"  # on command specs: "fixed" | "optional" | "none" (section 2)
    extended: bool = False  # may use the FF lo hi length form
    max_length: int = 0  # longest content the splitter believes
    # content length for building, from the fields (for layouts whose size is not fixed)
    content_length: Callable[[dict[str, Any]], int] | None = field(default=None, compare=False)
    # a layout-specific consistency check of parsed fields and content length -> reason or None
    check: Callable[[dict[str, Any], int], str | None] | None = field(default=None, compare=False)
    # what its fields mean where this layout gives a name its own meaning (fields.py), over FIELDS
    fields: Mapping[str, Field] | None = field(default=None, compare=False)
    # engineering units for parsed fields, from the field table
    units: Callable[[dict[str, Any]], dict[str, Any]] = field(default=derive, compare=False)
    flat: tuple[struct.Struct, tuple[str, ...]] | None = field(default=None, compare=False)
    compiled: Construct | None = field(default=None, compare=False)
    slots: tuple[Slot, ...] = field(default=(), compare=False)  # the layout's fields on the wire

    def __post_init__(self) -> None:
        object.__setattr__(self, "flat", _flat(self.struct) if isinstance(self.struct, Struct) else None)
        object.__setattr__(self, "slots", slots(self.struct))
        if self.fields is not None:
            object.__setattr__(self, "units", deriver(self.fields))
        if not self.max_length:
            short_or_long = MAX_EXTENDED_LENGTH if self.extended else MAX_SHORT_LENGTH
            longest = max(self.lengths) if self.lengths else short_or_long
            object.__setattr__(self, "max_length", longest)

    def parser(self) -> Construct:
        """construct's compiled parser, made on first use: compiling every layout cost a
        fifth of a second at each start, and the flat layouts (most frames) never need it."""
        if self.compiled is None:
            object.__setattr__(self, "compiled", self.struct.compile())
        return self.compiled

    def field(self, name: str) -> Field:
        """The metadata of one of its fields."""
        own = self.fields
        return own[name] if own is not None and name in own else FIELDS[name]

    def flat_field(self, name: str) -> tuple[struct.Struct, int] | None:
        """(a struct of the field alone, its offset in the content) in a flat layout of one code a
        field; None when the layout is not that, or has no such field."""
        if self.flat is None or self.extended:
            return None
        st, names = self.flat
        order, codes = st.format[0], st.format[1:]
        if order not in "<>=!@" or not codes.isalpha() or len(codes) != len(names) or name not in names:
            return None  # counts or padding in the format: not one code a field
        k = names.index(name)
        return struct.Struct(order + codes[k]), struct.calcsize(order + codes[:k])


def ack_struct() -> Struct:
    """The optional action response of section 6.3: id, result (0x01 success, 0x00 failure)."""
    return Struct("servo_id" / u8, "result" / u8)


def pair(
    cmd_id: int,
    name: str,
    title: str,
    section: str,
    request: Construct,
    response: Construct | None,
    *,
    response_type: str,
    response_section: str | None = None,
    documented: bool = True,
    request_lengths: frozenset[int] | None = None,
    response_lengths: frozenset[int] | None = None,
    **extra: Any,
) -> list[Spec]:
    """The command Spec of `cmd_id` and, when it has one, its response Spec.

    Flat layouts get their one allowed length from the layout itself.
    """

    def lengths(st: Construct, given: frozenset[int] | None) -> frozenset[int] | None:
        if given is not None:
            return given
        flat = _flat(st) if isinstance(st, Struct) else None
        return frozenset((flat[0].size,)) if flat else None

    req_extra = {k: v for k, v in extra.items() if not k.startswith("response_")}
    specs = [
        Spec("command", cmd_id, name, title, section, request, lengths(request, request_lengths),
             documented, response_type, **req_extra)
    ]
    if response is not None:
        resp_extra = {k[len("response_"):]: v for k, v in extra.items() if k.startswith("response_")}
        specs.append(
            Spec("response", cmd_id, name, title, response_section or section, response,
                 lengths(response, response_lengths), documented, **resp_extra)
        )
    return specs
