"""Display filters: a small Wireshark-style language for selecting records.

A filter is compiled once into closures and applied to each record (the
JSON-lines object printed for a frame or junk run). A chain of `||` or `&&` is
one list tested in a loop, and `!` only swaps a test with its negation, so no
length of chain makes parsing or testing recurse deeper; only parentheses do,
and they nest at most MAX_NESTING deep.

Grammar (EBNF)::

    filter   = or ;
    or       = and , { ( "||" | "or" ) , and } ;
    and      = not , { ( "&&" | "and" ) , not } ;
    not      = ( "!" | "not" ) , not | primary ;
    primary  = "(" , or , ")" | test ;
    test     = name , [ relation , value | "contains" , value | "in" , set ] ;
    relation = "==" | "!=" | "<" | "<=" | ">" | ">="
             | "eq" | "ne" | "lt" | "le" | "gt" | "ge" ;
    set      = "{" , element , { [ "," ] , element } , "}" ;
    element  = value | number , ".." , number ;
    value    = number | string | "true" | "false" | bytes | word ;
    bytes    = hexdigit , hexdigit , ":" , hexdigit , hexdigit , { ":" , hexdigit , hexdigit } ;
    number   = [ "-" ] , ( "0x" , hexdigit , { hexdigit }
                         | digit , { digit } , [ "." , digit , { digit } ]
                           , [ ( "e" | "E" ) , [ "+" | "-" ] , digit , { digit } ] ) ;
    string   = '"' , { character | '\\"' | '\\\\' } , '"' ;
    name     = word , { "." , word } ;         (* not starting with a digit *)
    word     = ( letter | digit | "_" ) , { letter | digit | "_" | "-" } ;

Semantics:

- A name `x` is the record's top-level key `x` (other than the containers
  `fields` and `units`), else `fields.x`, else `units.x`; `fields.x` and
  `units.x` name a container explicitly.
- `frame`, `junk`, `command`, `response` and `finding` are record tests: the
  record's type, its direction, and a non-empty `findings` list.
- Any other bare name is a presence test, as in Wireshark: `servo` is true when
  the record has a servo (0 included), `turns` when it has that field, a list
  name when the list is not empty; `!x` when it has not. A bare boolean is true
  when present and true, and `!x` when present and false, so `!checksum_ok`
  selects bad checksums and never matches junk.
- Every name has a kind, known before the filter runs: a number, a string, a
  boolean, a name from a closed set, or a list of one of these. Record keys
  are as RECORD_KEYS says (README "JSON lines"); fields as the dissectors'
  layouts declare them; units as `derive` makes them (`_tables`). The closed
  sets: `cmd` the command names and `unknown`, `dir`, `type`, `reason`,
  `findings` the rule ids of the catalog as the filter compiles,
  `status_flags` the status bits, `finding.severity` the severities.
- As in Wireshark, a value a name can never hold is an error, not a test
  that is always false: `servo == abc` (a number), `checksum_ok == 1` (a
  boolean), `cmd == 3`, `servo contains 3`; and so is a name outside its
  closed set, with the closest one suggested (`cmd == pingg`, `findings
  contains resp.mising`). Command names have no order: `cmd < m` compares
  text, its bound need not be a command. A name of no known kind (one no
  dissector gives, with `known_fields` None) is not checked: its values
  compare only with their own kind, anything else is false.
- `true` and `false` are booleans; other bare words are strings
  (`cmd == read_position`); keywords such as `and` or `in` need quotes.
- A comparison on a missing field is false, `!=` included. On a list (a
  repeated field) a comparison or `in` holds when it holds for one element;
  `!=` when the list has elements and none is equal, so an empty list, like a
  missing field, matches no comparison.
- `contains` is a substring test on strings and a membership test on lists.
  Against a string an unquoted value is taken as written.
- `raw` and the fields the field table types `bytes` (`data`) are byte
  strings, as in Wireshark: a value is hex, `124C01`, `12:4c:01`, `12-4c-01`
  or `12.4c.01` (quoted or not), in any case, and compares as bytes:
  `raw == 124C01010161`, `raw contains 4c:01` (at a byte boundary only: `c0`
  is not in `0c01`). Anything else is an error: `raw contains 1`.
- `in {...}` is set membership; `a..b` inside a set is an inclusive range.
- `!` on a comparison or a combination is its plain negation, as in
  Wireshark: `!(servo == 3)` matches junk.
- `finding.severity` is the severities of a record's findings, ordered info <
  warning < error: `finding.severity >= warning` keeps the records with a
  finding of warning or error. They are the findings' own (`--rule` may have
  changed them), so they come from the Event: the filter's view of a record
  (`records.filter_record`) is the printed record plus this one key, which
  the output never prints. The predicate stays a function of one dict, and
  the JSON-lines contract is untouched. `findings contains ID` (or
  `findings == ID`) tests the rule ids.
- Digits are ASCII 0-9. Another script's digit, which int() would read (`١`,
  Arabic-Indic one), is a word character: `servo == ١` is an error, as any
  word against a number is, never a test that looks like none.
- Integers are exact in any length of writing (`000...3`, `0x...`), and
  numbers compare exactly: `n == 1.0000000000000000000000001` is not frame 1
  (see _number); a number beyond a float's range (about 1.8e308: `1e999`, a
  400-digit integer) is an error, never infinity.

A FilterError names the column and shows at most EXCERPT characters of the
filter around it, on one line.
"""
from __future__ import annotations

import difflib
import functools
import math
import operator
import re
import sys
from collections import defaultdict
from collections.abc import Callable, Collection, Iterable
from dataclasses import dataclass, replace
from functools import cache
from typing import Any, NamedTuple

from analyzer.model import COMMAND, JUNK_REASONS, RESPONSE
from analyzer.options import SEVERITIES
from analyzer.output.records import SEVERITY
from analyzer.rules import RULES
from dissectors import BY_NAME, REGISTRY, UNKNOWN, layout_fields
from dissectors.units import DATA_IDS, NO_DATA_POSITION, STATUS_BITS

Record = dict[str, Any]
Predicate = Callable[[Record], bool]

# Exact types, so that bools never pass for numbers (True == 1 in Python).
_NUM = frozenset({int, float})
_STR = frozenset({str})
_BOOL = frozenset({bool})


@dataclass(frozen=True)
class Kind:
    """What a name holds, so that a filter is checked against it before it runs."""

    noun: str  # "number", "string", "boolean", or what `names` are, e.g. "command name"
    types: frozenset[type]  # the values it compares with: _NUM, _STR or _BOOL
    many: bool = False  # a list of such values
    names: Collection[str] | None = None  # all the values there are, read as each filter compiles
    ordered: bool = False  # `names` are in rank order

    def __str__(self) -> str:
        if not self.many:
            return f"a {self.noun}"
        return f"a list of {self.noun[:-1] + 'ies' if self.noun.endswith('y') else self.noun + 's'}"


NUMBER, STRING, BOOLEAN = Kind("number", _NUM), Kind("string", _STR), Kind("boolean", _BOOL)
# Bytes, as a record holds them (lowercase hex), compared as bytes: see _as_bytes.
BYTES = Kind("byte string", _STR)


def _names(noun: str, names: Collection[str], many: bool = False, ordered: bool = False) -> Kind:
    return Kind(noun, _STR, many, names, ordered)



# The top-level keys of a record (README "JSON lines") and what each holds, and
# finding.severity, which the filter's view of a record adds (records.filter_record).
# Always accepted as names.
RECORD_KEYS: dict[str, Kind] = {
    "type": _names("record type", ("frame", "junk")),
    "n": NUMBER, "t": NUMBER, "t_lo": NUMBER, "t_hi": NUMBER, "t_end": NUMBER, "t_end_lo": NUMBER, "t_end_hi": NUMBER,
    "channel": NUMBER,
    "dir": _names("direction", (COMMAND, RESPONSE)),
    "cmd_id": NUMBER,
    "cmd": _names("command name", (*BY_NAME, UNKNOWN)),
    "servo": NUMBER, "length": NUMBER, "raw": BYTES,
    "checksum_ok": BOOLEAN, "truncated": BOOLEAN, "malformed": STRING, "documented": BOOLEAN,
    "reason": _names("junk reason", JUNK_REASONS),
    "findings": _names("rule id", RULES, many=True),  # the live catalog: rules may be added
    "request_in": NUMBER, "response_in": replace(NUMBER, many=True), "latency_s": NUMBER, "latency_s_lo": NUMBER,
    "latency_s_hi": NUMBER, "interval_s": NUMBER, "interval_s_lo": NUMBER, "interval_s_hi": NUMBER,
    SEVERITY: _names("severity", SEVERITIES, many=True, ordered=True),
}
# Units whose values are names from a closed set.
_NAMED_UNITS = {"status_flags": _names("status flag", STATUS_BITS, many=True)}

RECORD_TESTS: dict[str, Predicate] = {
    "frame": lambda r: r.get("type") == "frame",
    "junk": lambda r: r.get("type") == "junk",
    "command": lambda r: r.get("dir") == "command",
    "response": lambda r: r.get("dir") == "response",
    "finding": lambda r: bool(r.get("findings")),
}
# The key each record test reads.
_TESTED = {"frame": "type", "junk": "type", "command": "dir", "response": "dir", "finding": "findings"}

_CONTAINERS = ("fields", "units")
_OR, _AND, _NOT = ("||", "or"), ("&&", "and"), ("!", "not")
_RELATIONS: dict[str, Callable[[Any, Any], bool]] = {
    "==": operator.eq, "!=": operator.ne, "<": operator.lt,
    "<=": operator.le, ">": operator.gt, ">=": operator.ge,
}
_WORD_RELATIONS = {"eq": "==", "ne": "!=", "lt": "<", "le": "<=", "gt": ">", "ge": ">="}
_KEYWORDS = frozenset({"or", "and", "not", "contains", "in", *_WORD_RELATIONS})

_TOKEN = re.compile(
    r"""
    (?P<space>\s+)
  | (?P<bytes>[0-9a-fA-F]{2}(?::[0-9a-fA-F]{2})+(?![\w:]))
  | (?P<number>-?(?:0[xX][0-9a-fA-F]+|[0-9]+(?:\.[0-9]+)?(?:[eE][-+]?[0-9]+)?)(?![\w-]|\.\w))
  | (?P<word>\w[\w-]*(?:\.\w[\w-]*)*)
  | (?P<op>&&|\|\||==|!=|<=|>=|\.\.|[<>!(){},])
  | (?P<string>")
  | (?P<bad>.)
    """,
    re.VERBOSE | re.DOTALL,
)
_BAD_OPERATORS = {"=": "==", "&": "&&", "|": "||"}
# A byte string as Wireshark writes one: 124c01, or bytes apart by one of : - . (12:4c:01), any case.
_BYTE_STRING = re.compile(r"(?:[0-9a-f]{2})+|[0-9a-f]{2}([:.-])[0-9a-f]{2}(?:\1[0-9a-f]{2})*", re.IGNORECASE)
_FLOAT_DIGITS = len(str(int(sys.float_info.max)))  # a longer integer is beyond every float
# Each level of parentheses is a few frames of the parser's recursion and of the
# predicate's; this keeps both far from Python's limit, whoever calls them.
MAX_NESTING = 100


class FilterError(ValueError):
    """A filter that does not compile: `message` about `column` (1-based) of `text`, the filter.

    str() is one line however long the filter: the column, the filter around it
    (at most EXCERPT characters) and the message.
    """

    def __init__(self, message: str, column: int, text: str = "") -> None:
        super().__init__(message, column)
        self.message = message
        self.column = column
        self.text = text

    def __str__(self) -> str:
        return f"at column {self.column}: '{_excerpt(self.text, self.column)}': {self.message}"


EXCERPT = 80


def _printable(text: str) -> str:
    """`text` with control characters (newlines too) escaped, so a message stays one line."""
    return text if text.isprintable() else "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def _short(text: str, limit: int = 24) -> str:
    """A piece of the filter for a message: short and printable."""
    return _printable(text if len(text) <= limit else text[: limit - 3] + "...")


def _quote(text: str) -> str:
    return f"'{_short(text)}'"


def _excerpt(text: str, column: int) -> str:
    """The filter around `column`: all of it when short, else EXCERPT characters with '...' where cut."""
    if len(text) <= EXCERPT:
        return _printable(text)
    start = max(0, min(column - 1 - EXCERPT // 4, len(text) - EXCERPT))
    end = start + EXCERPT
    return ("..." if start else "") + _printable(text[start:end]) + ("..." if end < len(text) else "")


class _Missing:
    """The value of an absent field: falsy, and of no comparable type."""

    __slots__ = ()

    def __bool__(self) -> bool:
        return False


MISSING = _Missing()


class _Token(NamedTuple):
    kind: str  # "op", "word", "number", "string" or "end"
    text: str  # as written
    column: int
    value: Any = None


class _Literal(NamedTuple):
    value: Any
    text: str  # what `contains` looks for in a string
    column: int
    written: str  # as in the filter


@dataclass(frozen=True, slots=True)
class _Node:
    """A compiled test and, when it differs from `not test`, its negation (`!x` on a bare name).

    The shape is kept for the filter over the index's columns (colfilter.py): a test names the one
    key of a record it reads; a chain keeps its parts, and whether `!` inverts it.
    """

    test: Predicate
    negated: Predicate | None = None
    name: str | None = None  # a test: the record's key it reads
    parts: tuple[_Node, ...] = ()  # a chain: its tests, `||` (decisive True) or `&&`
    decisive: bool = False
    inverted: bool = False  # under `!`
    # A comparison: its relation, value and the types it compares with (as in _compare).
    compare: tuple[Callable[[Any, Any], bool], Any, frozenset[type]] | None = None

    def negate(self) -> _Node:
        test, negated = self.test, self.negated
        flipped = negated if negated is not None else lambda r: not test(r)
        return _Node(flipped, test, self.name, self.parts, self.decisive, not self.inverted, self.compare)


def _number(text: str, column: int) -> object:
    """The value of a number token, exact (an int, a float or a Decimal); anything beyond a float's range refused.

    A whole number is an int (1.0 and 1e23 too); another an equal float when the float prints
    as written (0.015: so it equals the float a record prints as 0.015), else a Decimal
    (1.0000000000000000000000001, which no float is), which Python compares exactly with a
    record's int or float: a record's 1 is not it.
    """
    from decimal import Decimal, InvalidOperation

    digits = text.lstrip("-").lstrip("0")
    value: int | float
    if digits[:1] in ("x", "X"):
        value = int(text, 16)  # linear in the digits, unlike decimal
    elif any(c in text for c in ".eE"):
        try:
            exact = Decimal(text)
        except InvalidOperation:  # an exponent of 19 digits or more
            exact = Decimal("Infinity")
        value = float(exact)  # infinity beyond a float's range
        if exact == exact.to_integral_value() and math.isfinite(value):
            value = int(exact)
        elif math.isfinite(value) and Decimal(repr(value)) != exact:
            return exact
    elif len(digits) > _FLOAT_DIGITS:
        value = math.inf  # int() would refuse it, and it is out of range anyway
    else:
        value = int(digits or "0") * (-1 if text[0] == "-" else 1)
    if not abs(value) <= sys.float_info.max:
        raise FilterError(f"number {_quote(text)} is out of range (at most about 1.8e308)", column)
    return value


def _scan_string(text: str, start: int) -> tuple[str, int]:
    """The decoded string opening at `start`, and the index just past its closing quote."""
    out: list[str] = []
    i = start + 1
    while i < len(text):
        c = text[i]
        if c == '"':
            return "".join(out), i + 1
        if c == "\\":
            escaped = text[i + 1 : i + 2]
            if not escaped:
                break
            if escaped not in ('"', "\\"):
                bad = _quote("\\" + escaped)
                raise FilterError(f"invalid escape {bad}; only \\\" and \\\\ are allowed", i + 1)
            c = escaped
            i += 1
        out.append(c)
        i += 1
    raise FilterError("unterminated string", start + 1)


def _tokenize(text: str) -> list[_Token]:
    tokens: list[_Token] = []
    pos = 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        assert m is not None and m.lastgroup is not None  # the "bad" alternative matches any character
        kind, column = m.lastgroup, pos + 1
        if kind == "string":
            value, pos = _scan_string(text, pos)
            tokens.append(_Token("string", text[column - 1 : pos], column, value))
            continue
        if kind == "bad":
            char = m.group()
            if char in _BAD_OPERATORS:
                raise FilterError(f"unknown operator '{char}'; did you mean '{_BAD_OPERATORS[char]}'?", column)
            raise FilterError(f"unexpected character {_quote(char)}", column)
        if kind == "number":
            tokens.append(_Token(kind, m.group(), column, _number(m.group(), column)))
        elif kind != "space":
            tokens.append(_Token(kind, m.group(), column, m.group()))
        pos = m.end()
    tokens.append(_Token("end", "", len(text) + 1))
    return tokens


def getter(name: str) -> Callable[[Record], Any]:
    container, dot, key = name.partition(".")
    if dot and container in _CONTAINERS:

        def get_in(r: Record) -> Any:
            c = r.get(container)
            return c.get(key, MISSING) if type(c) is dict else MISSING

        return get_in
    top = name not in _CONTAINERS

    def get(r: Record) -> Any:
        v = r.get(name, MISSING) if top else MISSING
        if v is MISSING:
            f = r.get("fields")
            if f:
                v = f.get(name, MISSING)
            if v is MISSING:
                u = r.get("units")
                if u:
                    v = u.get(name, MISSING)
        return v

    return get


def _types(value: Any) -> frozenset[type]:
    """What a literal compares with; a number (a Decimal too) with a record's ints and floats."""
    return _BOOL if type(value) is bool else _STR if type(value) is str else _NUM


def _compare(get: Callable[[Record], Any], op: str, lit: _Literal) -> Predicate:
    rel, want, types = _RELATIONS[op], lit.value, _types(lit.value)
    if op == "!=":

        def none_equal(r: Record) -> bool:
            v = get(r)
            if type(v) is list:
                return bool(v) and not any(type(e) in types and e == want for e in v)
            return type(v) in types and v != want

        return none_equal

    def test(r: Record) -> bool:
        v = get(r)
        if type(v) is list:
            return any(type(e) in types and rel(e, want) for e in v)
        return type(v) in types and rel(v, want)

    return test


def _contains(get: Callable[[Record], Any], lit: _Literal) -> Predicate:
    want, text, types = lit.value, lit.text, _types(lit.value)

    def matches(e: Any) -> bool:
        return e == text if type(e) is str else type(e) in types and e == want

    def test(r: Record) -> bool:
        v = get(r)
        if type(v) is str:
            return text in v
        if type(v) is list:
            return any(matches(e) for e in v)
        return False

    return test


def _contains_bytes(get: Callable[[Record], Any], lit: _Literal) -> Predicate:
    """`contains` on bytes in hex: found at a byte's start, never across a nibble boundary (4c01 is not in 14c015)."""
    want = lit.value

    def test(r: Record) -> bool:
        v = get(r)
        if type(v) is not str:
            return False
        at = v.find(want)
        while at % 2:  # -1, not found, is odd too
            if at < 0:
                return False
            at = v.find(want, at + 1)
        return True

    return test


def _as_bytes(name: str, lit: _Literal) -> _Literal:
    """A byte string literal (124C01, 12:4c:01, 12-4c-01, 12.4c.01, or any of them quoted) as the
    lowercase hex a record holds, so that text compares as bytes do."""
    written = lit.value if type(lit.value) is str else lit.written  # a number token: as written (0012, 12e4)
    if not _BYTE_STRING.fullmatch(written):
        raise FilterError(f"{name} is {BYTES}; {_short(lit.written)} is not (e.g. 124c01 or 12:4c:01)", lit.column)
    hexed = re.sub("[:.-]", "", written).lower()
    return lit._replace(value=hexed, text=hexed)


def _member(get: Callable[[Record], Any], values: list[_Literal], ranges: list[tuple[float, float]]) -> Predicate:
    # One set per kind, so that {1} never holds True.
    nums = {v.value for v in values if _types(v.value) is _NUM}
    strs = {v.value for v in values if _types(v.value) is _STR}
    bools = {v.value for v in values if _types(v.value) is _BOOL}

    def one(v: Any) -> bool:
        t = type(v)
        if t is str:
            return v in strs
        if t is bool:
            return v in bools
        if t in _NUM:
            return v in nums or any(lo <= v <= hi for lo, hi in ranges)
        return False

    def test(r: Record) -> bool:
        v = get(r)
        return any(one(e) for e in v) if type(v) is list else one(v)

    return test


# A value of each type, for sample fields.
_SAMPLE: dict[type, Any] = {int: 1, float: 1.0, bool: True, str: "00", list: [], dict: {}}


def _kind_of(types: set[type], elements: set[type]) -> Kind | None:
    """The kind of values of these types (lists: of these elements), None when they are of no one kind."""
    types = types - {type(None)}  # null may stand for any value
    if types == {list}:
        kind = _kind_of(elements, set())
        return replace(kind, many=True) if kind is not None and not kind.many else None
    kinds = {NUMBER if t in _NUM else STRING if t is str else BOOLEAN if t is bool else None for t in types}
    return kinds.pop() if len(kinds) == 1 else None


@cache
def _tables() -> tuple[dict[str, Kind | None], dict[str, Kind | None], dict[str, Kind | None]]:
    """The kinds of bare names, of `fields.x` and of `units.x`.

    Fields are as the field table says of the layouts' names; units as `Spec.units` (`derive`) makes
    them from sample fields: each layout's fields, with every data_id, and the
    vendor's "no data" position.
    """
    types: dict[str, dict[str, set[type]]] = {"fields": defaultdict(set), "units": defaultdict(set)}
    elements: dict[str, set[type]] = defaultdict(set)
    variants = [{}, *({"data_id": d} for d in DATA_IDS), {"position": NO_DATA_POSITION, "turns": 0}]
    for spec in REGISTRY.values():
        sample: dict[str, Any] = {}
        for name, value_types in layout_fields(spec):
            types["fields"][name] |= value_types
            sample.update((name, _SAMPLE[t]) for t in value_types)
        for variant in variants:
            for name, value in spec.units({**sample, **variant}).items():
                types["units"][name].add(type(value))
                if type(value) is list:
                    elements[name].update(map(type, value))
    fields = {name: _kind_of(t, set()) for name, t in types["fields"].items()}
    fields.update((name, BYTES) for spec in REGISTRY.values() for name, _ in layout_fields(spec)
                  if spec.field(name).type == "bytes")
    units = {name: _NAMED_UNITS.get(name) or _kind_of(t, elements[name]) for name, t in types["units"].items()}
    bare: dict[str, Kind | None] = {}
    for name in fields.keys() | units.keys():
        f, u = fields.get(name), units.get(name)
        bare[name] = f if name not in units else u if name not in fields or f == u else None
    return {**bare, **RECORD_KEYS}, fields, units


def _kind(name: str) -> Kind | None:
    """What `name` holds, None when that is not known (a name no dissector gives)."""
    bare, fields, units = _tables()
    container, dot, key = name.partition(".")
    if dot and container in _CONTAINERS:
        return (fields if container == "fields" else units).get(key)
    return bare.get(name)


def _present(get: Callable[[Record], Any], name: str) -> _Node:
    """A bare name that is not a boolean: the field is there (a list: not empty), as in Wireshark."""
    def there(r: Record) -> bool:
        v = get(r)
        return v is not MISSING and v is not None and v != []

    return _Node(there, lambda r: not there(r), name)


def _truthy(get: Callable[[Record], Any], name: str) -> _Node:
    def falsy(r: Record) -> bool:
        v = get(r)
        return v is not MISSING and not v

    return _Node(lambda r: bool(get(r)), falsy, name)


def _chain(nodes: list[_Node], decisive: bool) -> _Node:
    """`a || b || ...` (True decides) or `a && b && ...` (False does) as one loop: no recursion per term.

    Every test returns a real bool, so `is` is enough.
    """
    if len(nodes) == 1:
        return nodes[0]
    tests = tuple(n.test for n in nodes)

    def test(r: Record) -> bool:
        for t in tests:
            if t(r) is decisive:
                return decisive
        return not decisive

    return _Node(test, parts=tuple(nodes), decisive=decisive)


def _check(name: str, kind: Kind, lit: _Literal, named: bool = True) -> None:
    """A value that `name` can never hold is an error, as in Wireshark; `named`: check it is one of its names."""
    if _types(lit.value) != kind.types:
        what = f" a {kind.noun}" if kind.many else ""
        raise FilterError(f"{name} is {kind}; {_short(lit.written)} is not{what}", lit.column)
    names = kind.names
    if named and names is not None and lit.value not in names:
        message = f"unknown {kind.noun} {_quote(lit.value)}"
        close = difflib.get_close_matches(lit.value, list(names), n=1)
        if close:
            message += f"; did you mean '{close[0]}'?"
        elif len(names) <= 8:
            message += f" (one of {', '.join(names)})"
        raise FilterError(message, lit.column)


def _ranked(kind: Kind, rel: str, lit: _Literal) -> list[_Literal]:
    """The names that `rel` holds for against `lit`, by their rank: `>= warning` is {warning, error}."""
    order = list(kind.names or ())
    want = order.index(lit.value)
    return [lit._replace(value=v, text=v) for i, v in enumerate(order) if _RELATIONS[rel](i, want)]


class _Parser:
    def __init__(self, text: str, known: frozenset[str] | None) -> None:
        self.tokens = _tokenize(text)
        self.pos = 0
        self.known = known
        self.depth = 0  # parentheses open around the current position
        self.getters: dict[str, Callable[[Record], Any]] = {}  # one a name, however often it is used

    def parse(self) -> _Node:
        if self._peek().kind == "end":
            raise FilterError("empty filter", 1)
        node = self._or(None)
        tok = self._peek()
        if tok.kind != "end":
            if self._at(")"):
                raise FilterError("unmatched ')'", tok.column)
            raise FilterError(f"expected '&&', '||' or end of filter, found {_quote(tok.text)}", tok.column)
        return node

    def _peek(self) -> _Token:
        return self.tokens[self.pos]

    def _advance(self) -> _Token:
        tok = self.tokens[self.pos]
        self.pos += 1
        return tok

    def _at(self, *spellings: str) -> bool:
        tok = self.tokens[self.pos]
        return tok.kind in ("op", "word") and tok.text in spellings

    def _expected(self, what: str, after: _Token | None) -> FilterError:
        tok = self._peek()
        message = f"expected {what}"
        if after is not None:
            message += f" after {_quote(after.text)}"
        if tok.kind != "end":
            message += f", found {_quote(tok.text)}"
        return FilterError(message, tok.column)

    def _or(self, after: _Token | None) -> _Node:
        nodes = [self._and(after)]
        while self._at(*_OR):
            op = self._advance()
            nodes.append(self._and(op))
        return _chain(nodes, True)

    def _and(self, after: _Token | None) -> _Node:
        nodes = [self._not(after)]
        while self._at(*_AND):
            op = self._advance()
            nodes.append(self._not(op))
        return _chain(nodes, False)

    def _not(self, after: _Token | None) -> _Node:
        negate = False
        while self._at(*_NOT):  # a loop, so a chain of any length is no deeper than one
            after = self._advance()
            negate = not negate
        node = self._primary(after)
        return node.negate() if negate else node

    def _primary(self, after: _Token | None) -> _Node:
        if not self._at("("):
            return self._test(after)
        lparen = self._advance()
        if self.depth == MAX_NESTING:
            raise FilterError(f"the filter nests too deeply (more than {MAX_NESTING} parentheses)", lparen.column)
        self.depth += 1
        node = self._or(lparen)
        self.depth -= 1
        tok = self._peek()
        if tok.kind == "end":
            raise FilterError("unclosed '('", lparen.column)
        if not self._at(")"):
            raise FilterError(f"expected '&&', '||' or ')', found {_quote(tok.text)}", tok.column)
        self._advance()
        return node

    def _test(self, after: _Token | None) -> _Node:
        tok = self._peek()
        if tok.kind != "word" or tok.text in _KEYWORDS or tok.text in ("true", "false") or tok.text[0].isdigit():
            raise self._expected("a test", after)
        name = self._advance().text
        if name in RECORD_TESTS:
            if self._at(*_RELATIONS, *_WORD_RELATIONS, "contains", "in"):
                raise FilterError(f"{_quote(name)} is a record test and cannot be compared", self._peek().column)
            return _Node(RECORD_TESTS[name], name=_TESTED[name])
        self._check_name(name, tok.column)
        get = self.getters.get(name) or self.getters.setdefault(name, getter(name))
        kind = _kind(name)
        if self._at(*_RELATIONS, *_WORD_RELATIONS):
            op = self._advance()
            rel, lit = _WORD_RELATIONS.get(op.text, op.text), self._value(op)
            if kind is BYTES:
                lit = _as_bytes(name, lit)
            compare = (_RELATIONS[rel], lit.value, _types(lit.value))
            if kind is None:
                return _Node(_compare(get, rel, lit), name=name, compare=compare)
            # Names in no order (commands) compare as text, a bound need not be one of them.
            _check(name, kind, lit, named=rel in ("==", "!=") or kind.ordered)
            if kind.ordered and rel not in ("==", "!="):
                return _Node(_member(get, _ranked(kind, rel, lit), []), name=name)
            return _Node(_compare(get, rel, lit), name=name, compare=compare)
        if self._at("contains"):
            op = self._advance()
            lit = self._value(op)
            if kind is BYTES:
                return _Node(_contains_bytes(get, _as_bytes(name, lit)), name=name)
            if kind is not None and kind.many:
                _check(name, kind, lit)
            elif kind is not None and kind.types != _STR:
                raise FilterError(f"{name} is {kind}; 'contains' needs a string or a list", op.column)
            return _Node(_contains(get, lit), name=name)
        if self._at("in"):
            return _Node(self._set(get, self._advance(), name, kind), name=name)
        return _truthy(get, name) if kind is None or (kind.types == _BOOL and not kind.many) else _present(get, name)

    def _check_name(self, name: str, column: int) -> None:
        if self.known is None:
            return
        container, dot, key = name.partition(".")
        if dot and container in _CONTAINERS:
            if key in self.known:
                return
            candidates = [f"{container}.{k}" for k in self.known]
        else:
            if name in self.known or name in RECORD_KEYS:
                return
            candidates = [*self.known, *RECORD_KEYS, *RECORD_TESTS]
        message = f"unknown field {_quote(name)}"
        close = difflib.get_close_matches(name, candidates, n=1)
        if close:
            message += f"; did you mean '{close[0]}'?"
        raise FilterError(message, column)

    def _value(self, after: _Token | None) -> _Literal:
        tok = self._peek()
        if tok.kind in ("number", "string"):
            self._advance()
            return _Literal(tok.value, tok.value if tok.kind == "string" else tok.text, tok.column, tok.text)
        if tok.kind == "bytes" or tok.kind == "word" and tok.text not in _KEYWORDS:
            self._advance()
            value = {"true": True, "false": False}.get(tok.text, tok.text)
            return _Literal(value, tok.text, tok.column, tok.text)
        raise self._expected("a value", after)

    def _set(self, get: Callable[[Record], Any], in_tok: _Token, name: str, kind: Kind | None) -> Predicate:
        if not self._at("{"):
            raise self._expected("'{'", in_tok)
        brace = self._advance()
        values: list[_Literal] = []
        ranges: list[tuple[float, float]] = []
        after: _Token | None = brace
        while True:
            lo = self._value(after)
            if self._at(".."):
                dots = self._advance()
                hi = self._value(dots)
                for bound in (lo, hi):
                    if _types(bound.value) is not _NUM:
                        raise FilterError("range bounds must be numbers", bound.column)
                if lo.value > hi.value:
                    raise FilterError(f"empty range {_quote(f'{lo.text}..{hi.text}')}", lo.column)
                if kind is not None:
                    _check(name, kind, lo._replace(written=f"{lo.written}..{hi.written}"))
                ranges.append((lo.value, hi.value))
            else:
                if kind is BYTES:
                    lo = _as_bytes(name, lo)
                if kind is not None:
                    _check(name, kind, lo)
                values.append(lo)
            if self._at("}"):
                self._advance()
                return _member(get, values, ranges)
            if self._peek().kind == "end":
                raise FilterError("unclosed '{'", brace.column)
            after = self._advance() if self._at(",") else None


def compile_filter(text: str, known_fields: Iterable[str] | None = None) -> Predicate:
    """A predicate over records for the display filter `text`.

    With `known_fields`, names that are neither known fields, record keys nor
    record tests are rejected, with the closest match suggested.
    """
    known = None if known_fields is None else frozenset(known_fields)
    try:
        node = _Parser(text, known).parse()
    except FilterError as e:
        e.text = text
        raise
    keep = functools.partial(node.test)  # called at C speed, and it can carry the plan
    keep.plan = node  # type: ignore[attr-defined]
    return keep


def plan_of(keep: Predicate) -> _Node | None:
    """The compiled shape of a filter from compile_filter (None for any other predicate)."""
    plan = getattr(keep, "plan", None)
    return plan if isinstance(plan, _Node) else None
