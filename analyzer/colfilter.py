"""Display filters over the frame index's columns: a block of records at a time, not a record.

A compiled filter keeps its shape (filters._Node). Each test reads one key of a record; where the
index's columns give that key's value, the test is run once per distinct value, on a record of
that one key, and the answers are spread over the block in C (`bytes(map(...))`, `translate`), so
the columns' answer is the record's by construction. A flat layout's field is unpacked from the
capture's bytes at its offset, a unit derived from those fields, `raw` read from the bytes. What
the columns do not give (a malformed frame's reason, a field or unit of a layout that is not flat,
or of a frame not whole) is tested on the whole record, and only for the rows the rest of the
filter let through; a chain tests its cheap parts first.

A row set is a Python int with a byte per row (1: in): `&`, `|` and `^` run over a million rows at
once, and `itertools.compress` turns it back into row numbers.
"""
from __future__ import annotations

import functools
from collections.abc import Callable, Hashable, Iterable
from itertools import compress, repeat
from typing import Any

from dissectors import REGISTRY, UNKNOWN, Spec, layout_fields
from dissectors.units import UNIT_KEYS

from .filters import MISSING, RECORD_KEYS, _Node
from .index import CHECKSUM_BAD, CHECKSUM_OK, JUNK_KINDS, KINDS, MALFORMED, NO_TIME, TRUNCATED, UNDOCUMENTED, FrameIndex
from .output.records import SEVERITY, filter_record

ROW = object()  # a value the columns do not give: the row's record is tested
_NO = 0
_YES = 1
_ASK = 2  # in a truth table: test the record
_YES_OF = bytes(int(b == _YES) for b in range(256))  # translate: the rows in
_ASK_OF = bytes(int(b == _ASK) for b in range(256))  # the rows to test on their record
BLOCK = 1 << 18  # rows a call covers at most (run_filter's step)

Keys = Callable[[], Iterable[Hashable]]  # a fresh pass over the block's keys, one a row
Value = Callable[[Any], Any]  # a key to the record's value (MISSING, ROW)


def select(index: FrameIndex, plan: _Node, lo: int, hi: int) -> list[int]:
    """The records from lo to hi (from 0, analysed) that the filter `plan` keeps."""
    if hi <= lo:
        return []
    ev = _Block(index, lo, hi)
    mask = ev.node(plan, ev.all)
    return list(compress(range(lo, hi), mask.to_bytes(hi - lo, "little")))


def _ones(n: int) -> int:
    return int.from_bytes(b"\x01" * n, "little")


class _Block:
    def __init__(self, index: FrameIndex, lo: int, hi: int) -> None:
        self.ix, self.lo, self.hi, self.n = index, lo, hi, hi - lo
        self.all = _ones(self.n)
        self._records: dict[int, dict[str, Any]] = {}  # row -> its record, for the tests the columns cannot answer

    def node(self, node: _Node, cand: int) -> int:
        """The rows of `cand` that `node` keeps."""
        if not cand:
            return 0
        if not node.parts:
            return self._test(node, cand)
        parts = sorted(node.parts, key=_cost)  # the cheap parts first: the dear ones see fewer rows
        if node.decisive:  # a || b || ...: each part over the rows not yet in
            out, rest = 0, cand
            for part in parts:
                got = self.node(part, rest)
                out, rest = out | got, rest ^ got
                if not rest:
                    break
        else:  # a && b && ...: each part over the rows still in
            out = cand
            for part in parts:
                out = self.node(part, out)
                if not out:
                    break
        return cand ^ out if node.inverted else out

    def _test(self, node: _Node, cand: int) -> int:
        source = None if node.name is None else _source(self, node.name)
        if source is None:
            return self._by_record(node, cand)
        keys, value, wrap = source
        one = _answer(node, value, wrap)
        if keys is _EACH:  # a value a row: no two alike to share an answer; only the candidates asked
            out = bytearray(self.n)
            lo = self.lo
            for k in compress(range(self.n), cand.to_bytes(self.n, "little")):
                out[k] = one(lo + k)
            table = bytes(out)
        else:
            truth = {k: one(k) for k in set(keys())}
            if len(truth) == 1:
                table = bytes(repeat(next(iter(truth.values())), self.n))
            else:
                table = bytes(map(truth.__getitem__, keys()))
        yes = int.from_bytes(table.translate(_YES_OF), "little") & cand
        if _ASK in table:
            yes |= self._by_record(node, int.from_bytes(table.translate(_ASK_OF), "little") & cand)
        return yes

    def _by_record(self, node: _Node, cand: int) -> int:
        """The rows of `cand` whose whole record `node` keeps."""
        if not cand:
            return 0
        out = bytearray(self.n)
        records, ix, lo, test = self._records, self.ix, self.lo, node.test
        for k in compress(range(self.n), cand.to_bytes(self.n, "little")):
            r = records.get(k)
            if r is None:
                r = records[k] = filter_record(ix.event(lo + k))
            if test(r):
                out[k] = 1
        return int.from_bytes(out, "little")


# What a test costs a row, roughly: decided per distinct value of a column; a value a row from the
# columns or the bytes; units derived from a frame's fields; the whole record.
_CATEGORICAL = frozenset(("type", "dir", "reason", "channel", "cmd_id", "servo", "cmd", "length", "checksum_ok",
                          "truncated", "documented", "malformed", "findings", SEVERITY))


def _cost(node: _Node) -> int:
    if node.parts:
        return max(map(_cost, node.parts))
    name = node.name
    if name is None:
        return 3
    if name in _CATEGORICAL:
        return 0
    if name in RECORD_KEYS or name.startswith("fields.") or name not in UNIT_KEYS and not name.startswith("units."):
        return 1
    return 2


def _EACH() -> Iterable[Hashable]:
    """Keys that are the rows themselves (their values are the rows')."""
    raise AssertionError("not iterated: _Block._test maps the rows")


def _answer(node: _Node, value: Value, wrap: Callable[[Any], dict[str, Any]]) -> Callable[[Any], int]:
    """A key's answer: the test on a record of its value alone, or a comparison's own rule on a
    value that is not a list (filters._compare: of the literal's kind, and the relation holds)."""
    test = node.test
    if node.compare is None:
        def ask(k: Any) -> int:
            v = value(k)
            return _ASK if v is ROW else _YES if test(wrap(v)) else _NO
        return ask
    rel, want, types = node.compare
    no, yes = (_YES, _NO) if node.inverted else (_NO, _YES)

    def compare(k: Any) -> int:
        v = value(k)
        if type(v) is list or v is ROW:
            return _ASK if v is ROW else _YES if test(wrap(v)) else _NO
        return yes if type(v) in types and rel(v, want) else no
    return compare


def _bare(name: str) -> Callable[[Any], dict[str, Any]]:
    return lambda v: {} if v is MISSING else {name: v}


def _in_fields(name: str) -> Callable[[Any], dict[str, Any]]:
    return lambda v: {} if v is MISSING else {"fields": {name: v}}


def _seconds(t: int | None) -> float | None:
    return None if t is None else t / 1e9


def _source(b: _Block, name: str) -> tuple[Keys, Value, Callable[[Any], dict[str, Any]]] | None:
    """How the columns give `name` over the block: (keys, key to value, value to a record of it), or None."""
    ix, lo, hi = b.ix, b.lo, b.hi
    kind = ix.kind[lo:hi]

    def zipped(*cols: Any) -> Keys:
        return lambda: zip(*(c[lo:hi] for c in cols), strict=True)

    if name == "type":
        return lambda: kind, lambda k: "frame" if k < JUNK_KINDS else "junk", _bare(name)
    if name == "dir":
        return lambda: kind, lambda k: KINDS[k] if k < JUNK_KINDS else MISSING, _bare(name)
    if name == "reason":
        return lambda: kind, lambda k: KINDS[k] if k >= JUNK_KINDS else MISSING, _bare(name)
    if name == "channel":
        return lambda: ix.channel[lo:hi], lambda k: k, _bare(name)
    if name == "cmd_id" or name == "servo":
        col = ix.cmd_id if name == "cmd_id" else ix.servo
        return zipped(ix.kind, col), lambda k: MISSING if k[0] >= JUNK_KINDS else None if k[1] == -1 else k[1], \
            _bare(name)
    if name == "cmd":
        return zipped(ix.kind, ix.cmd_id), lambda k: MISSING if k[0] >= JUNK_KINDS else _name(k[0], k[1]), _bare(name)
    if name == "length":
        return zipped(ix.kind, ix.length, ix.size), \
            lambda k: k[2] if k[0] >= JUNK_KINDS else None if k[1] == -1 else k[1], _bare(name)
    if name in _FLAGS:
        return zipped(ix.kind, ix.flags), lambda k: MISSING if k[0] >= JUNK_KINDS else _FLAGS[name](k[1]), _bare(name)
    if name == "n":
        return _EACH, lambda i: i + 1, _bare(name)
    if name == "t":
        t = ix.t
        return _EACH, lambda i: None if (v := t[i]) == NO_TIME else v / 1e9, _bare(name)
    if name == "raw":
        streams, offset, size, channel = ix.streams, ix.offset, ix.size, ix.channel
        return _EACH, lambda i: streams[channel[i]][offset[i]:offset[i] + size[i]].hex(), _bare(name)
    if name == "findings" or name == SEVERITY:
        return _findings(b, name)
    if name == "response_in":
        return _EACH, lambda i: MISSING if ix.kind[i] >= JUNK_KINDS else _response_in(ix, i), _bare(name)
    if name in _PER_ROW:
        get = _PER_ROW[name]
        return _EACH, lambda i: get(ix, i), _bare(name)
    container, dot, key = name.partition(".")
    if dot and container == "fields":
        return _field(b, key)
    if not dot and name not in RECORD_KEYS and name not in UNIT_KEYS:
        return _field(b, name)
    if dot and container == "units" or not dot and name not in RECORD_KEYS:
        return _derived(b, key if dot else name, bare=not dot)
    return None


def _derived(b: _Block, name: str, bare: bool) -> tuple[Keys, Value, Callable[[Any], dict[str, Any]]]:
    """A unit (or, `bare`, a field else a unit, as filters.getter looks), from a whole frame of a flat
    layout: its fields unpacked and its units derived, as the dissector does, once per content."""
    ix = b.ix
    kinds, cmds, flags, size = ix.kind, ix.cmd_id, ix.flags, ix.size
    streams, offset, channel = ix.streams, ix.offset, ix.channel
    layouts: dict[int, tuple[Any, tuple[str, ...], int, Callable[[dict[str, Any]], dict[str, Any]]] | None] = {}
    seen: dict[tuple[int, bytes], Any] = {}  # (layout, content) -> its value: a poll repeats its answers
    bad = TRUNCATED | MALFORMED

    def value(i: int) -> Any:
        k = kinds[i]
        if k >= JUNK_KINDS:
            return MISSING
        key = k << 16 | cmds[i] & 0xFFFF
        if key not in layouts:
            spec = REGISTRY.get((KINDS[k], cmds[i]))
            layouts[key] = None if spec is None or spec.flat is None or spec.extended else (
                spec.flat[0], spec.flat[1], 5 + spec.flat[0].size, spec.units)
        layout = layouts[key]
        if layout is None or flags[i] & bad or size[i] != layout[2]:
            return ROW  # unknown (no units), not flat, or not whole: its record says
        at = offset[i] + 4
        content = bytes(streams[channel[i]][at:at + layout[0].size])
        got = seen.get((key, content), ())
        if got == ():
            fields = dict(zip(layout[1], layout[0].unpack(content), strict=True))
            got = fields.get(name, MISSING) if bare else MISSING
            if got is MISSING:
                got = layout[3](fields).get(name, MISSING)
            if len(seen) < 65536:
                seen[(key, content)] = got
        return got

    return _EACH, value, lambda v: {} if v is MISSING else {"units": {name: v}}


def _name(kind: int, cmd_id: int) -> str:
    spec = None if cmd_id == -1 else REGISTRY.get((KINDS[kind], cmd_id))
    return UNKNOWN if spec is None else spec.name


_FLAGS: dict[str, Callable[[int], Any]] = {
    "checksum_ok": lambda f: True if f & CHECKSUM_OK else False if f & CHECKSUM_BAD else None,
    "truncated": lambda f: bool(f & TRUNCATED),
    "documented": lambda f: not f & UNDOCUMENTED,
    "malformed": lambda f: ROW if f & MALFORMED else None,  # its reason is not in the columns
}


def _frame_only(get: Callable[[FrameIndex, int], Any]) -> Callable[[FrameIndex, int], Any]:
    return lambda ix, i: MISSING if ix.kind[i] >= JUNK_KINDS else get(ix, i)


def _bounds(ix: FrameIndex, i: int, which: str) -> float | None:
    """t_lo, t_hi, t_end_lo or t_end_hi of frame i, as FrameIndex.item makes them."""
    t, te = ix.t_ns(i), ix.t_end_ns(i)
    if t is None or te is None:
        return None
    w = ix.width
    if which == "t_lo":
        return (t - w("t_lo", i)) / 1e9
    if which == "t_hi":
        return (t + w("t_hi", i)) / 1e9
    if which == "t_end_lo":
        return (te - w("end_lo", i)) / 1e9
    return (te + w("end_hi", i)) / 1e9


def _lat(ix: FrameIndex, i: int, which: str) -> float | None:
    """latency_s, _lo or _hi of record i, as FrameIndex.event makes them."""
    lat = ix.latency[i]
    if lat == -1:
        odd = ix._odd.get(("latency", i + 1))
        if odd is None:
            return None
        lat = odd
    if which == "_lo":
        return (lat - ix.width("lat_lo", i)) / 1e9
    if which == "_hi":
        return (lat + ix.width("lat_hi", i)) / 1e9
    return lat / 1e9


def _interval(ix: FrameIndex, i: int, which: str) -> float | None:
    interval = ix.width("interval", i) - 1
    if interval < 0:
        return None
    if which == "_lo":
        return (interval - ix.width("int_lo", i)) / 1e9
    if which == "_hi":
        return (interval + ix.width("int_hi", i)) / 1e9
    return interval / 1e9


def _by_name(get: Callable[[FrameIndex, int, str], Any], which: str, ix: FrameIndex, i: int) -> Any:
    return get(ix, i, which)


def _request_in(ix: FrameIndex, i: int) -> int | None:
    return ix.pair[i] if ix.responses[i] == -1 and ix.pair[i] else None


def _response_in(ix: FrameIndex, i: int) -> list[int] | None:
    count = ix.responses[i]
    if count == -1:
        return None
    return list(ix._more.get(i + 1, (ix.pair[i],) if count else ()))


# Keys a row's own columns give, one value a row (FrameIndex.event's reading of them).
_PER_ROW: dict[str, Callable[[FrameIndex, int], Any]] = {
    "t_end": lambda ix, i: _seconds(ix.t_end_ns(i)),
    "request_in": _frame_only(_request_in),
}
for _k in ("t_lo", "t_hi", "t_end_lo", "t_end_hi"):
    _PER_ROW[_k] = _frame_only(functools.partial(_by_name, _bounds, _k))
for _s in ("", "_lo", "_hi"):
    _PER_ROW[f"latency_s{_s}"] = _frame_only(functools.partial(_by_name, _lat, _s))
    _PER_ROW[f"interval_s{_s}"] = _frame_only(functools.partial(_by_name, _interval, _s))


def _findings(b: _Block, name: str) -> tuple[Keys, Value, Callable[[Any], dict[str, Any]]]:
    """Most rows have none: one key for them all, a key of its own for each row with some."""
    ix, lo, hi = b.ix, b.lo, b.hi
    severity = name == SEVERITY
    some: dict[int, tuple[str, ...]] = {}
    for n, found in list(ix.findings.items()):  # a copy: the index may be growing
        if lo < n <= hi:
            some[n - 1] = tuple(f.severity if severity else f.rule for f in found)

    def keys() -> Iterable[Hashable]:
        return [some.get(i, ()) for i in range(lo, hi)] if some else repeat((), hi - lo)

    return keys, list, _bare(name)


def _field(b: _Block, name: str) -> tuple[Keys, Value, Callable[[Any], dict[str, Any]]] | None:
    """A field's value, unpacked from the bytes of each whole frame of a flat layout that has it.

    Other frames of those layouts (cut, malformed) and of layouts with the field that are not flat
    are tested on their record; junk and frames of layouts without it have none (and when the name
    is bare and a unit's too, units may give it: None is returned, the records decide)."""
    wrap = _in_fields(name)
    # kind << 16 | cmd_id -> (unpack, the field's offset in the frame, a whole frame's size), or None: not flat
    at: dict[int, tuple[Callable[..., tuple[Any, ...]], int, int] | None] = {}
    for (kind_name, cmd_id), spec in REGISTRY.items():
        if name in _field_names(spec):
            pos = spec.flat_field(name)
            at[KINDS.index(kind_name) << 16 | cmd_id] = None if pos is None else (
                pos[0].unpack_from, 4 + pos[1], 5 + _flat_size(spec))
    ix, lo, hi = b.ix, b.lo, b.hi
    kinds, cmds, flags, size = ix.kind, ix.cmd_id, ix.flags, ix.size
    if not any(k << 16 | c & 0xFFFF in at for k, c in set(zip(kinds[lo:hi], cmds[lo:hi], strict=True))):
        return lambda: repeat(-1, hi - lo), lambda k: MISSING, wrap
    streams, offset, channel = ix.streams, ix.offset, ix.channel
    get, bad = at.get, TRUNCATED | MALFORMED

    def value(i: int) -> Any:
        pos: Any = get(kinds[i] << 16 | cmds[i] & 0xFFFF, ())
        if pos == ():
            return MISSING
        if pos is None or flags[i] & bad or size[i] != pos[2]:
            return ROW
        return pos[0](streams[channel[i]], offset[i] + pos[1])[0]

    return _EACH, value, wrap


def _field_names(spec: Spec) -> frozenset[str]:
    return frozenset(n for n, _ in layout_fields(spec))


def _flat_size(spec: Spec) -> int:
    assert spec.flat is not None
    size: int = spec.flat[0].size
    return size
