"""The Wireshark Lua dissector, generated from the dissector registry and the field table.

Built at run time (`servoshark wireshark install` or `print`), never stored in the
package: the tables at its top are written from `dissectors.REGISTRY`, `dissectors.fields`
and the frame rules of `analyzer.rules` of the servoshark that runs, so the file a user
installs cannot drift from that servoshark's decode, and there is no build step to forget.
The code below the tables is fixed: the resynchronising splitter of `analyzer/framing.py`,
ported (the same decisions, so the same frames and junk), and the dissection of a frame.

Registered for LINKTYPE_USER0 (wtap encapsulation 45). On the upper-PDU link type (252)
Wireshark's exported_pdu dissector hands a packet whose "proto name" tag (12) is
`servoshark` to the dissector of that name, which a Lua Proto registers as its own.

Each pcapng packet is one serial read, so a frame may span packets: on the first pass
(`pinfo.visited` false) every read is fed, in order, to the splitter of its interface,
and each frame or junk run is kept under the packet that holds its last byte; any pass
shows a packet's records from that table (a frame from several packets is a new data
source, "Reassembled frame"). What only the end of the capture decides (a frame cut
off by it) is decided at the first packet of the second pass, so give tshark `-2`.
"""
from __future__ import annotations

from typing import Any

from analyzer import __version__
from analyzer.framing import MAX_FRAME, MAX_JUNK, UNKNOWN_MAX_LENGTH
from analyzer.rules import RULES
from dissectors import REGISTRY
from dissectors.common import Spec
from dissectors.envelope import EXTENDED, HEADERS, MODULUS
from dissectors.fields import (
    ADC_RANGE,
    BITS_KEY,
    DATA_IDS,
    DATA_VALUES,
    ENVELOPE,
    FIELDS,
    NO_DATA_POSITION,
    NTC_B,
    NTC_T0_K,
    STATUS_BITS,
    WHEEL_MODE_FIELDS,
    Field,
    Slot,
    names,
    value_field,
)
from dissectors.units import UNIT_TYPES

PROTOCOL = "servoshark"
WTAP_ENCAP_USER0 = 45  # Wireshark's encapsulation number for LINKTYPE_USER0 (147)
# The rules the dissection itself decides, shown as expert info under the same ids.
EXPERT_RULES = ("frame.checksum", "frame.length", "frame.truncated", "frame.unknown_command",
                "frame.undocumented_command", "bus.junk")
_GROUPS = {"frame.checksum": "CHECKSUM", "frame.length": "MALFORMED", "frame.truncated": "MALFORMED",
           "frame.unknown_command": "UNDECODED", "frame.undocumented_command": "PROTOCOL", "bus.junk": "PROTOCOL"}
_SEVERITIES = {"info": "NOTE", "warning": "WARN", "error": "ERROR"}
# The Lua check of each layout's own consistency check (dissectors: Spec.check).
_CHECKS = {"_value_width": "data_width", "_sync_check": "sync_length"}
# Names that are also record keys: the layout's field is `fields.NAME`, as in servoshark's filters.
_RECORD_KEYS = frozenset(ENVELOPE) | {"cmd"}


def _lua(value: object) -> str:
    """A Python value as a Lua literal."""
    if value is None:
        return "nil"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(int(value))
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return '"' + "".join(c if c.isprintable() and c not in '"\\' else f"\\{ord(c)}" if ord(c) < 128
                             else c for c in value) + '"'
    if isinstance(value, (list, tuple)):
        return "{" + ", ".join(map(_lua, value)) + "}"
    if isinstance(value, dict):
        return "{" + ", ".join(f"[{_lua(k)}] = {_lua(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"no Lua literal for {value!r}")


def filter_name(name: str) -> str:
    """The Wireshark field of a layout's field: servoshark.NAME, or servoshark.fields.NAME where
    the bare name is a record key (a sync's inner `cmd` and record `length`)."""
    return f"{PROTOCOL}.fields.{name}" if name in _RECORD_KEYS else f"{PROTOCOL}.{name}"


def _field(f: Field) -> dict[str, Any]:
    """What the Lua side needs of a field: its conversion to units."""
    out: dict[str, Any] = {"title": f.title}
    if f.quantity is not None:
        out.update(key=f.unit_key, divisor=f.quantity.divisor, symbol=f.quantity.symbol, fmt=f.quantity.fmt)
    elif f.unit:
        out["unit"] = f.unit
    if f.name_key is not None:
        out.update(name_key=f.name_key, values={int(k): v for k, v in (f.values or {}).items()}, unknown=f.unknown,
                   mask=f.mask)
    if f.flag is not None:
        out.update(flag=f.flag[0], flag_bit=f.flag[1])
    if f.bits:
        out["bits"] = True
    return out


def _slots(slots: tuple[Slot, ...], spec: Spec) -> list[dict[str, Any]]:
    return [{"name": s.name, "key": filter_name(s.name)[len(PROTOCOL) + 1:], "size": s.size, "signed": s.signed,
             "bytes": spec.field(s.name).type == "bytes",
             "records": None if s.records is None else {int(k): _slots(v, spec) for k, v in s.records.items()}}
            for s in slots]


def _specs() -> dict[int, dict[int, dict[str, Any]]]:
    out: dict[int, dict[int, dict[str, Any]]] = {h[0]: {} for h in HEADERS.values()}
    for (kind, cmd_id), spec in sorted(REGISTRY.items()):
        check = None
        if spec.check is not None:
            check = _CHECKS[spec.check.__name__]  # a check with no Lua twin is a KeyError here, and a test fails
        elif kind == "response" and cmd_id == 0x03:
            check = "data_width"
        own = {name: _field(f) for name, f in (spec.fields or {}).items()}
        out[HEADERS[kind][0]][cmd_id] = {
            "name": spec.name, "title": spec.title, "section": spec.section, "documented": spec.documented,
            "lengths": None if spec.lengths is None else {n: True for n in sorted(spec.lengths)},
            "longest": spec.max_length, "extended": spec.extended, "flat": spec.flat is not None,
            "slots": _slots(spec.slots, spec), "check": check, "own": own or None,
        }
    return out


def _protofields() -> list[str]:
    """ProtoField declarations: the envelope, every content field, and every unit, under servoshark's names."""
    lines = []

    def add(key: str, ctor: str) -> None:
        lines.append(f"F[{_lua(key)}] = {ctor}")

    for name, f in ENVELOPE.items():
        add(name, _protofield(f"{PROTOCOL}.{name}", f))
    for key, title, ctor in (("cmd", "Command", "string"), ("dir", "Direction", "string"),
                             ("servo", "Servo", "uint8"), ("checksum_ok", "Checksum OK", "bool"),
                             ("truncated", "Truncated", "bool"), ("malformed", "Malformed", "string"),
                             ("documented", "Documented", "bool"), ("n", "Record number", "uint32"),
                             ("junk", "Junk", "bytes"), ("reason", "Junk reason", "string"),
                             ("reassembled_in", "Reassembled in", "framenum")):
        add(key, f'ProtoField.{ctor}("{PROTOCOL}.{key}", {_lua(title)})')
    seen: dict[str, Field] = {}
    for spec in REGISTRY.values():
        for name in names(spec.slots):
            seen.setdefault(name, FIELDS.get(name) or spec.field(name))  # shared names: the shared field
    for name, f in seen.items():
        if f.type != "none":
            add(filter_name(name)[len(PROTOCOL) + 1:], _protofield(filter_name(name), f))
    for bit, flag in enumerate(STATUS_BITS):
        add(f"status.{flag}", f'ProtoField.bool("{PROTOCOL}.status.{flag}", {_lua(flag)}, 8, nil, {1 << bit})')
    # Units, as `derive` names them: numbers are doubles, names strings, status flags one string each.
    kinds = {float: "double", str: "string", bool: "bool", int: "uint32", list: "string"}
    titles = _unit_titles()
    for key, typ in UNIT_TYPES.items():
        if key != "records":
            add(key, f'ProtoField.{kinds[typ]}("{PROTOCOL}.{key}", {_lua(titles.get(key, key))})')
    return lines


def _protofield(abbr: str, f: Field) -> str:
    desc = _lua(f.description or None)
    if f.type == "bytes":
        return f'ProtoField.bytes("{abbr}", {_lua(f.title)}, base.SPACE, {desc})'
    values = _lua({int(k): v for k, v in f.values.items()}) if f.values else "nil"
    base = "base.HEX" if f.name in ("mode", "cmd", "cmd_id", "checksum") else "base.DEC"
    return f'ProtoField.{f.type}("{abbr}", {_lua(f.title)}, {base}, {values}, nil, {desc})'


def _unit_titles() -> dict[str, str]:
    """Display names of the units keys, from the fields that give them."""
    out = {"no_data": "No data (the vendor's marker)", BITS_KEY: "Status flag"}
    for f in (*FIELDS.values(), *WHEEL_MODE_FIELDS.values(), *DATA_VALUES.values()):
        if f.quantity is not None and f.unit_key is not None:
            out.setdefault(f.unit_key, f"{f.title} ({f.quantity.symbol})")
        if f.flag is not None:
            out.setdefault(f.flag[0], f.flag[0].capitalize())
        if f.name_key is not None:
            out.setdefault(f.name_key, f"{f.title} name" if f.unknown is not None else f.name_key.capitalize())
    return out


def _tables() -> str:
    experts = {rule: {"text": RULES[rule].description, "group": _GROUPS[rule],
                      "severity": _SEVERITIES[RULES[rule].severity]} for rule in EXPERT_RULES}
    data_values = {}
    for data_id, info in DATA_IDS.items():
        vf = value_field(data_id)
        entry = _field(vf)
        if vf.quantity is not None:
            entry["key"] = "value" + vf.quantity.suffix
        data_values[int(data_id)] = {"width": 8 * info.size, "signed": info.signed, **entry}
    fields = {name: _field(f) for name, f in FIELDS.items()}
    parts = [
        f"local VERSION = {_lua(__version__)}",
        f"local WTAP_ENCAP_USER0 = {WTAP_ENCAP_USER0}",
        f"local MAX_JUNK, MAX_FRAME, UNKNOWN_MAX_LENGTH = {MAX_JUNK}, {MAX_FRAME}, {UNKNOWN_MAX_LENGTH}",
        f"local NO_DATA_POSITION = {NO_DATA_POSITION}",
        f"local HEADER2 = {_lua({h[0]: h[1] for h in HEADERS.values()})}",
        f"local KIND = {_lua({h[0]: kind for kind, h in HEADERS.items()})}",
        f"local EXTENDED, MODULUS = {EXTENDED}, {MODULUS}",
        f"local NTC_B, NTC_T0_K, ADC_RANGE = {NTC_B}, {NTC_T0_K}, {ADC_RANGE}",
        f"local BITS_KEY = {_lua(BITS_KEY)}",
        f"local STATUS_BITS = {_lua(list(STATUS_BITS))}",
        f"local SPECS = {_lua(_specs())}",
        f"local FIELDS = {_lua(fields)}",
        f"local DATA_VALUES = {_lua(data_values)}",
        f"local EXPERTS = {_lua(experts)}",
        "local F = {}",
        *_protofields(),
    ]
    return "\n".join(parts) + "\n"


def generate() -> str:
    """The whole Lua dissector, as text."""
    head = (f"-- servoshark {__version__}: Wireshark dissector for the UART/RS485 bus-servo protocol.\n"
            "-- Generated by `servoshark wireshark install` from servoshark's dissector registry and\n"
            "-- field table; regenerate it rather than edit it.\n")
    return head + _tables() + _RUNTIME


_RUNTIME = r'''
local proto = Proto("servoshark", "Bus servo protocol (servoshark)")
local field_list = {}
for _, f in pairs(F) do field_list[#field_list + 1] = f end
proto.fields = field_list
local X = {}
local expert_list = {}
for id, e in pairs(EXPERTS) do
    X[id] = ProtoExpert.new("servoshark." .. id, e.text, expert.group[e.group], expert.severity[e.severity])
    expert_list[#expert_list + 1] = X[id]
end
proto.experts = expert_list
local f_interface = Field.new("frame.interface_id")

local band = bit32.band
local NEED, GOOD, SUSPECT, CUT, FALSE = 0, 1, 2, 3, 4

-- The splitter of analyzer/framing.py, with the same decisions. Positions are 0-based
-- offsets into st.buf (a string); st.base is the stream offset of its first byte.
local function byte(st, i) return st.buf:byte(i + 1) end

local function search(buf, pos, stop)
    stop = stop or #buf
    local a = buf:find("\18\76", pos + 1, true)
    local b = buf:find("\5\28", pos + 1, true)
    local m = (a and b) and math.min(a, b) or a or b
    if m and m + 1 <= stop then return m - 1 end
    return nil
end

local function limits(st, h, cmd)
    local s = SPECS[byte(st, h)][cmd]
    if s == nil then return UNKNOWN_MAX_LENGTH, nil, false, false end
    return s.longest, s.lengths, s.extended, true
end

local function look(st, h, final)
    local n = #st.buf
    if h + 4 > n then
        if not final then return NEED end
        return (n - h >= 2) and CUT or FALSE, n, (n - h > 2) and byte(st, h + 2) or nil, nil, false
    end
    local cmd, length = byte(st, h + 2), byte(st, h + 3)
    local longest, lengths, extended, known = limits(st, h, cmd)
    local head = 4
    if length == EXTENDED and extended then
        if h + 6 > n then return final and CUT or NEED, n, cmd, nil, false end
        length, head = byte(st, h + 4) + 256 * byte(st, h + 5), 6
    end
    if length > longest and head == 6 then return FALSE, 0, cmd, length, false end
    local e = h + head + length + 1
    if e > n then return final and CUT or NEED, e, cmd, length, false end
    local sum = 0
    for i = h + 1, e - 1 do sum = sum + st.buf:byte(i) end
    local ok = sum % MODULUS == byte(st, e - 1)
    local allowed
    if lengths then allowed = lengths[length] == true else allowed = length <= longest and known end
    return (ok and allowed) and GOOD or SUSPECT, e, cmd, length, ok
end

local function plausible(st, h, cmd, length)
    if cmd == nil or length == nil then return true end
    local longest, lengths, _, known = limits(st, h, cmd)
    if not known then return false end
    if lengths then return lengths[length] == true end
    return length <= longest
end

local function segments(st, a, b)
    -- the (packet, offset, length) pieces of stream bytes [a, b)
    local out = {}
    for _, c in ipairs(st.chunks) do
        local lo, hi = math.max(a, c.begin), math.min(b, c.stop)
        if lo < hi then out[#out + 1] = {pkt = c.pkt, off = c.off + lo - c.begin, len = hi - lo} end
    end
    return out
end

local function emit(st, rec, a, b)
    rec.n = st.shared.next_n
    st.shared.next_n = st.shared.next_n + 1
    rec.segs = segments(st, st.base + a, st.base + b)
    local last = rec.segs[#rec.segs].pkt
    local list = st.shared.records[last]
    if list == nil then list = {}; st.shared.records[last] = list end
    list[#list + 1] = rec
    for _, s in ipairs(rec.segs) do
        if s.pkt ~= last then
            local cont = st.shared.continued[s.pkt] or {}
            cont[#cont + 1] = {off = s.off, len = s.len, into = last}
            st.shared.continued[s.pkt] = cont
        end
    end
end

local function emit_junk(st, upto, before_frame, at_end)
    local start = st.junk
    if start == nil then return end
    local raw = st.buf:sub(start + 1, upto)
    local reason
    local b0, b1 = raw:byte(1), raw:byte(2)
    if b0 and HEADER2[b0] == b1 then
        reason = "false_header"
    elseif (before_frame or (at_end and upto == #st.buf)) and st.base + start == 0 and #raw < MAX_FRAME then
        reason = "capture_start"
    elseif at_end and #raw == 1 and HEADER2[b0] then
        reason = "capture_end"
    else
        reason = "noise"
    end
    emit(st, {junk = true, raw = raw, reason = reason}, start, upto)
    st.junk = (upto < st.pos) and upto or nil
end

local function skip_to(st, pos)
    if pos > st.pos then
        if st.junk == nil then st.junk = st.pos end
        st.pos = pos
        while st.junk ~= nil and st.pos - st.junk >= MAX_JUNK do emit_junk(st, st.junk + MAX_JUNK) end
    end
end

local function frame(st, h, e, cmd, length, ok, truncated, at_end)
    if st.junk ~= nil then emit_junk(st, h, true) end
    emit(st, {raw = st.buf:sub(h + 1, e), kind = KIND[byte(st, h)], cmd = cmd, length = length, ok = ok,
              truncated = truncated or false, at_end = at_end or false}, h, e)
    st.pos = e
end

local function inner(st, h, e, final)
    local pos = h + 1
    while true do
        local g = search(st.buf, pos, e)
        if g == nil then return -1 end
        local state = look(st, g, final)
        if state == NEED then return nil end
        if state == GOOD then return g end
        pos = g + 1
    end
end

local function next_is_frame(st, e, final)
    local n = #st.buf
    if e >= n - 1 then
        if not final then return nil end
        return e == n
    end
    return HEADER2[byte(st, e)] == byte(st, e + 1)
end

local function at_header(st, h, final)
    local state, e, cmd, length, ok = look(st, h, final)
    if state == NEED then return false end
    if state == GOOD then frame(st, h, e, cmd, length, true); return true end
    if state == FALSE then skip_to(st, h + 1); return true end
    local g = inner(st, h, state == SUSPECT and e or #st.buf, final)
    if g == nil then return false end
    if g >= 0 then
        if plausible(st, h, cmd, length) then frame(st, h, g, cmd, length, nil, true) else skip_to(st, g) end
        return true
    end
    if state == CUT then frame(st, h, #st.buf, cmd, length, nil, true, true); return true end
    local after = next_is_frame(st, e, final)
    if after == nil then return false end
    if after then frame(st, h, e, cmd, length, ok) else skip_to(st, h + 1) end
    return true
end

local function run(st, final)
    while true do
        local h = search(st.buf, st.pos)
        if h == nil then
            local e = #st.buf
            if not final and e > st.pos and HEADER2[st.buf:byte(e)] then e = e - 1 end
            skip_to(st, e)
            return
        end
        skip_to(st, h)
        if not at_header(st, h, final) then return end
    end
end

local function trim(st)
    local keep = st.junk or st.pos
    if keep > 0 then
        st.buf = st.buf:sub(keep + 1)
        st.base = st.base + keep
        st.pos = st.pos - keep
        if st.junk ~= nil then st.junk = st.junk - keep end
        local chunks = {}
        for _, c in ipairs(st.chunks) do if c.stop > st.base then chunks[#chunks + 1] = c end end
        st.chunks = chunks
    end
end

local function feed(st, data, pkt, off)
    local begin = st.base + #st.buf
    st.buf = st.buf .. data
    st.chunks[#st.chunks + 1] = {pkt = pkt, off = off, begin = begin, stop = begin + #data}
    run(st, false)
    trim(st)
end

local function flush(st)
    run(st, true)
    emit_junk(st, #st.buf, false, true)
    trim(st)
end

-- The capture's state: one splitter per interface, and the records under the packet of their last byte.
local capture

local function reset()
    capture = {splitters = {}, order = {}, fed = 0, final = nil,
               shared = {next_n = 1, records = {}, continued = {}}}
end
reset()

function proto.init() reset() end

local function splitter(channel)
    local st = capture.splitters[channel]
    if st == nil then
        st = {buf = "", base = 0, pos = 0, junk = nil, chunks = {}, shared = capture.shared}
        capture.splitters[channel] = st
        capture.order[#capture.order + 1] = channel
    end
    return st
end

-- -- dissection of one frame ---------------------------------------------------
local function bitlen(v)
    v = math.abs(v)
    local n = 0
    while v >= 1 do v = math.floor(v / 2); n = n + 1 end
    return n
end

local function temperature_c(adc)  -- dissectors/fields.py temperature_c
    if adc <= 0 or adc >= ADC_RANGE then return nil end
    local t = 1 / (math.log(adc / (ADC_RANGE - adc)) / NTC_B + 1 / NTC_T0_K) - 273.15
    return math.floor(t * 100 + 0.5) / 100
end

local function read(t, off, size, signed)
    if size > 4 then return nil end
    local r = t(off, size)
    return signed and r:le_int() or r:le_uint()
end

local function meaning(spec, name)
    return (spec.own and spec.own[name]) or FIELDS[name]
end

-- Adds the units of one field to the tree, as `derive` computes them; returns the text shown beside it.
local function units(node, range, m, v)
    local shown
    if m.divisor ~= nil then
        local conv
        if m.divisor == 0 then conv = temperature_c(v) else conv = v / m.divisor end
        if conv ~= nil then
            node:add(F[m.key], range, conv):set_generated()
            shown = string.format(m.fmt, conv) .. m.symbol
        end
    elseif m.unit ~= nil then
        shown = v .. " " .. m.unit
    end
    if m.flag ~= nil then
        node:add(F[m.flag], range, band(v, m.flag_bit) ~= 0):set_generated()
    end
    if m.name_key ~= nil then
        local key = (m.mask ~= 0) and band(v, m.mask) or v
        local name = m.values[key]
        if name == nil and m.unknown ~= nil then name = string.format(m.unknown, key) end
        if name ~= nil then
            node:add(F[m.name_key], range, name):set_generated()
            shown = (type(name) == "number") and (name .. " baud") or name
        end
    end
    if m.bits then
        local flags = {}
        for bit, flag in ipairs(STATUS_BITS) do
            if band(v, 2 ^ (bit - 1)) ~= 0 then
                flags[#flags + 1] = flag
                node:add(F[BITS_KEY], range, flag):set_generated()
            end
        end
        shown = (#flags > 0) and table.concat(flags, ",") or "ok"
    end
    return shown
end

local function add_field(node, s, t, off, size, v)
    local f = F[s.key]
    if s.bytes then return node:add(f, t(off, size)) end
    if s.name == "value" then return node:add(f, t(off, size), Int64.new(v)) end
    return node:add_le(f, t(off, size), v)
end

-- Fields of `slots` from t[start, stop): a table of values, and the malformed reason or nil.
local function parse(node, spec, slots, t, start, stop, values)
    local pos = start
    for _, s in ipairs(slots) do
        if s.records ~= nil then
            local d, count = values["length"], values["count"]
            local inner_slots = s.records[values["cmd"]]
            values.records = {}
            for i = 1, count do
                local rec_end = math.min(pos + d, stop)
                if rec_end - pos < d then return "content does not parse" end
                local rnode = node:add(proto, t(pos, rec_end - pos), "Record " .. i)
                local rvalues = {}
                if inner_slots ~= nil then
                    parse(rnode, spec, inner_slots, t, pos, rec_end, rvalues)
                    if rvalues.servo_id ~= nil then rnode:append_text(": servo " .. rvalues.servo_id) end
                end
                values.records[i] = rvalues
                pos = rec_end
            end
        else
            local size = s.size or (stop - pos)
            if size <= 0 and s.size == nil and not s.bytes then return "content does not parse" end
            if pos + size > stop then return nil, pos end
            local v
            local m = meaning(spec, s.name)
            if s.bytes then
                v = (size > 0) and tostring(t(pos, size):bytes()):lower() or ""
                add_field(node, s, t, pos, size, v)
            else
                local signed = s.signed
                if s.name == "value" and s.size == nil then
                    local dv = DATA_VALUES[values.data_id]
                    signed = dv ~= nil and dv.signed
                end
                v = read(t, pos, size, signed)
                if v == nil then return "content does not parse" end
                local item = add_field(node, s, t, pos, size, v)
                local shown
                if s.name == "value" and values.data_id ~= nil then
                    local dv = DATA_VALUES[values.data_id]
                    if dv ~= nil and bitlen(v) <= dv.width then shown = units(item, t(pos, size), dv, v) end
                else
                    shown = units(item, t(pos, size), m, v)
                end
                if s.name == "status" then
                    for bit, flag in ipairs(STATUS_BITS) do item:add(F["status." .. flag], t(pos, size)) end
                end
                if shown ~= nil then item:append_text(" (" .. shown .. ")") end
            end
            values[s.name] = v
            pos = pos + size
        end
    end
    return nil, pos
end

local function check_length(spec, values, n, reason)
    if spec.flat then
        local size = 0
        for _, s in ipairs(spec.slots) do size = size + s.size end
        if n ~= size then return "length " .. n .. ", expected " .. size end
        return nil
    end
    if reason then return reason end
    if spec.lengths and not spec.lengths[n] then return "length " .. n .. " not allowed" end
    if spec.check == "data_width" and values.data_id ~= nil then
        local dv = DATA_VALUES[values.data_id]
        if dv ~= nil and dv.width ~= 8 * (n - 2) then
            return "value is " .. (n - 2) .. " bytes; data_id " .. values.data_id .. " is " .. (dv.width / 8)
        end
    elseif spec.check == "sync_length" and values.length ~= nil and values.count ~= nil then
        local expected = values.length * values.count + 3
        if n ~= expected then return "length " .. n .. ", expected d*n+3 = " .. expected end
    end
    return nil
end

local function show_frame(rec, t, tree)
    local raw = rec.raw
    local len = #raw
    local kind = rec.kind
    local spec = rec.cmd and SPECS[raw:byte(1)][rec.cmd]
    local name = spec and spec.name or "unknown"
    local node = tree:add(proto, t(), "servoshark frame " .. rec.n .. ": " .. kind .. " " .. name)
    node:add(F.n, rec.n):set_generated()
    node:add(F.header, t(0, math.min(2, len)))
    node:add(F.dir, t(0, math.min(2, len)), kind):set_generated()
    local info = {kind == "command" and "cmd" or "rsp"}
    if len > 2 then
        node:add(F.cmd_id, t(2, 1))
        node:add(F.cmd, t(2, 1), name):set_generated()
    end
    local head = 4
    if len > 3 then
        if raw:byte(4) == EXTENDED and spec and spec.extended and len >= 6 then head = 6 end
        node:add_le(F.length, t(3, head - 3), rec.length or raw:byte(4))
    end
    local values = {}
    local servo
    local malformed
    if rec.truncated then
        node:add(F.truncated, t(), true):set_generated()
        node:add(F.malformed, t(), "truncated"):set_generated()
        node:add_proto_expert_info(X["frame.truncated"], "frame cut short (" .. len .. " bytes)")
        malformed = "truncated"
    elseif spec == nil then
        malformed = "unknown command"
        node:add(F.malformed, t(), malformed):set_generated()
        node:add_proto_expert_info(X["frame.unknown_command"], string.format("unknown command 0x%02x", rec.cmd))
    else
        local n = len - 1 - head
        local reason
        if n > 0 then reason = parse(node, spec, spec.slots, t, head, len - 1, values) end
        malformed = check_length(spec, values, n, reason)
        if malformed then
            node:add(F.malformed, t(head, math.max(n, 0)), malformed):set_generated()
            node:add_proto_expert_info(X["frame.length"], malformed)
        end
        if not spec.documented then
            node:add_proto_expert_info(X["frame.undocumented_command"], name .. ": known from vendor SDKs only")
        end
        if values.position == NO_DATA_POSITION and values.turns == 0 and values.voltage ~= nil then
            node:add(F.no_data, true):set_generated()
        end
        servo = values.servo_id
        if servo ~= nil then node:add(F.servo, t(head, 1), servo):set_generated() end
    end
    if not rec.truncated then
        local item = node:add(F.checksum, t(len - 1, 1))
        node:add(F.checksum_ok, t(len - 1, 1), rec.ok == true):set_generated()
        if rec.ok then
            item:append_text(" [correct]")
        else
            local sum = 0
            for i = 1, len - 1 do sum = sum + raw:byte(i) end
            item:append_text(string.format(" [incorrect, should be 0x%02x]", sum % MODULUS))
            item:add_proto_expert_info(X["frame.checksum"],
                string.format("checksum 0x%02x, the bytes sum to 0x%02x", raw:byte(len), sum % MODULUS))
        end
    end
    if spec then node:add(F.documented, spec.documented):set_generated() end
    info[#info + 1] = (servo == 255 and "all") or (servo ~= nil and tostring(servo)) or nil
    info[#info + 1] = name
    if rec.truncated then info[#info + 1] = "[truncated]"
    elseif rec.ok == false then info[#info + 1] = "[bad checksum]" end
    if spec and not spec.documented then info[#info + 1] = "[undocumented]" end
    if malformed and malformed ~= "truncated" and malformed ~= "unknown command" then
        info[#info + 1] = "[malformed]"
    end
    return table.concat(info, " ")
end

local function show_junk(rec, t, tree)
    local node = tree:add(proto, t(), "servoshark junk " .. rec.n .. ": " .. #rec.raw .. " bytes " .. rec.reason)
    node:add(F.n, rec.n):set_generated()
    node:add(F.junk, t())
    node:add(F.reason, t(), rec.reason):set_generated()
    node:add_proto_expert_info(X["bus.junk"], #rec.raw .. " bytes outside any frame (" .. rec.reason .. ")")
    return "junk " .. #rec.raw .. " bytes"
end

local function tohex(s)
    return (s:gsub(".", function(c) return string.format("%02x", c:byte()) end))
end

function proto.dissector(tvb, pinfo, tree)
    local pkt = pinfo.number
    if not pinfo.visited and pkt > capture.fed then
        capture.fed = pkt
        capture.final = nil
        local iface = f_interface()
        local channel = iface and iface.value or 0
        feed(splitter(channel), tvb:raw(), pkt, 0)
    elseif pinfo.visited and capture.final == nil then
        -- Every packet so far has been read: decide what only the end decides, on copies of the
        -- splitters, so that a capture still growing (a live one) goes on from where it was.
        local final = {next_n = capture.shared.next_n, records = {}, continued = {}}
        for _, channel in ipairs(capture.order) do
            local st = capture.splitters[channel]
            flush({buf = st.buf, base = st.base, pos = st.pos, junk = st.junk, chunks = {table.unpack(st.chunks)},
                   shared = final})
        end
        capture.final = final
    end
    pinfo.cols.protocol = "servoshark"
    local infos = {}
    local records = {table.unpack(capture.shared.records[pkt] or {})}
    local continued = {table.unpack(capture.shared.continued[pkt] or {})}
    if capture.final ~= nil then
        for _, rec in ipairs(capture.final.records[pkt] or {}) do records[#records + 1] = rec end
        for _, c in ipairs(capture.final.continued[pkt] or {}) do continued[#continued + 1] = c end
    end
    for _, rec in ipairs(records) do
        local t
        if #rec.segs == 1 and rec.segs[1].pkt == pkt then
            t = tvb:range(rec.segs[1].off, rec.segs[1].len):tvb()
        else
            t = ByteArray.new(tohex(rec.raw)):tvb("Reassembled frame")
        end
        infos[#infos + 1] = rec.junk and show_junk(rec, t, tree) or show_frame(rec, t, tree)
    end
    for _, c in ipairs(continued) do
        local item = tree:add(proto, tvb:range(c.off, c.len),
                              "servoshark: " .. c.len .. " bytes of a record in packet " .. c.into)
        item:add(F.reassembled_in, tvb:range(c.off, c.len), c.into):set_generated()
        infos[#infos + 1] = "[continued in " .. c.into .. "]"
    end
    if #infos == 0 then infos[1] = "[" .. tvb:len() .. " bytes, more to come]" end
    pinfo.cols.info = table.concat(infos, "; ")
    return tvb:len()
end

DissectorTable.get("wtap_encap"):add(WTAP_ENCAP_USER0, proto)
'''
