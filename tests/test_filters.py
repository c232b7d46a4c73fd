from __future__ import annotations

import json
from dataclasses import replace

import pytest

from analyzer.filters import EXCERPT, MAX_NESTING, RECORD_KEYS, FilterError, compile_filter
from dissectors import field_names
from dissectors.units import STATUS_BITS, UNIT_KEYS

from conftest import ROOT, one_error_line

COMMAND = {
    "type": "frame", "n": 3, "t": 0.0123, "t_end": 0.0125, "dir": "command", "cmd_id": 22,
    "cmd": "data_monitor", "servo": 0, "length": 1, "raw": "124c16010075", "checksum_ok": True,
    "truncated": False, "malformed": None, "documented": True, "fields": {"servo_id": 0}, "units": {},
}
RESPONSE = {
    "type": "frame", "n": 5, "t": 0.02, "t_end": 0.021, "dir": "response", "cmd_id": 22,
    "cmd": "data_monitor", "servo": 3, "length": 9, "raw": "051c1609004c1e", "checksum_ok": False,
    "truncated": False, "malformed": "short content", "documented": True,
    "fields": {"servo_id": 3, "voltage": 7811, "position": 2991, "status": 4, "name": "arm \"left\""},
    "units": {"voltage_v": 7.811, "position_deg": 299.1, "temperature_c": 30.5,
              "status_flags": ["stall"], "data_name": "power"},
    "findings": ["frame.checksum"], "request_in": 3, "latency_s": 0.0077,
}
JUNK = {"type": "junk", "n": 4, "t": None, "t_end": None, "raw": "ff00", "length": 2, "reason": "noise"}
LINKED = {
    "type": "frame", "n": 3, "dir": "command", "servo": -2, "cmd": "read_position", "checksum_ok": True,
    "findings": [], "response_in": [5, 7], "fields": {"fields": 1}, "units": {"servo": 99},
}
RECORDS = {"command": COMMAND, "response": RESPONSE, "junk": JUNK, "linked": LINKED}


def selected(text: str) -> set[str]:
    """The names of the sample records the filter selects."""
    predicate = compile_filter(text)
    return {name for name, record in RECORDS.items() if predicate(record)}


def error(text: str, known_fields: list[str] | None = None) -> FilterError:
    with pytest.raises(FilterError) as info:
        compile_filter(text, known_fields)
    return info.value


@pytest.mark.parametrize(
    "text, expected",
    [
        ("servo == 3", {"response"}),
        ("servo eq 3", {"response"}),
        ("servo != 3", {"command", "linked"}),
        ("servo ne 3", {"command", "linked"}),
        ("servo < 0", {"linked"}),
        ("servo lt 0", {"linked"}),
        ("servo <= 0", {"command", "linked"}),
        ("servo le 0", {"command", "linked"}),
        ("servo > 0", {"response"}),
        ("servo gt 0", {"response"}),
        ("servo >= 0", {"command", "response"}),
        ("servo ge 0", {"command", "response"}),
        ("servo==3", {"response"}),
        ("cmd == read_position", {"linked"}),
        ("cmd != read_position", {"command", "response"}),
        ('cmd == "data_monitor"', {"command", "response"}),
        ("cmd < e", {"command", "response"}),
        ("dir == response", {"response"}),
        ("reason == noise", {"junk"}),
        ("t > 0.015", {"response"}),
        ("voltage_v >= 7.811", {"response"}),
    ],
)
def test_comparisons(text: str, expected: set[str]) -> None:
    assert selected(text) == expected


@pytest.mark.parametrize(
    "text, expected",
    [
        ("cmd_id == 0x16", {"command", "response"}),
        ("cmd_id == 0X16", {"command", "response"}),
        ("servo == -2", {"linked"}),
        ("servo == -0x2", {"linked"}),
        ("servo == 3.0", {"response"}),
        ("position_deg == 299.1", {"response"}),
        ("temperature_c > -12.5", {"response"}),
        ("latency_s > 1e-3", {"response"}),
        ("latency_s < 1E2", {"response"}),
        ("voltage < 7.9e3", {"response"}),
        ("voltage == 007811", {"response"}),
    ],
)
def test_number_forms(text: str, expected: set[str]) -> None:
    assert selected(text) == expected


@pytest.mark.parametrize(
    "text, expected",
    [
        ("checksum_ok == true", {"command", "linked"}),
        ("checksum_ok == false", {"response"}),
        ("checksum_ok != true", {"response"}),
        ("truncated == false", {"command", "response"}),
        ("checksum_ok in {true}", {"command", "linked"}),
        # Bools and numbers never equal each other, whatever Python thinks.
        ("level == true", set()),
        ("name == 0", set()),
    ],
)
def test_booleans(text: str, expected: set[str]) -> None:
    assert selected(text) == expected
    assert not compile_filter(text)({"level": 1, "name": False})


@pytest.mark.parametrize(
    "text, expected",
    [
        # Names whose kind is not known (no dissector gives them) compare only with their own kind.
        ("name == 3", set()),
        ("name != 3", set()),
        ("name > 3", set()),
        ("name contains 3", set()),
        ("units.servo == \"99\"", set()),
        ("fields.fields == true", set()),
        ("fields.fields in {\"1\"}", set()),
        ("malformed != x", {"response"}),
    ],
)
def test_mismatched_kinds_are_false(text: str, expected: set[str]) -> None:
    assert selected(text) == expected


@pytest.mark.parametrize(
    "text, message, column",
    [
        ("servo == abc", "servo is a number; abc is not", 10),
        ("servo > abc", "servo is a number; abc is not", 9),
        ('servo == "3"', 'servo is a number; "3" is not', 10),
        ("servo == true", "servo is a number; true is not", 10),
        ("servo in {1 false}", "servo is a number; false is not", 13),
        ("servo in {1 a}", "servo is a number; a is not", 13),
        ("checksum_ok == 1", "checksum_ok is a boolean; 1 is not", 16),
        ("checksum_ok != 0", "checksum_ok is a boolean; 0 is not", 16),
        ("checksum_ok in {1}", "checksum_ok is a boolean; 1 is not", 17),
        ("checksum_ok == yes", "checksum_ok is a boolean; yes is not", 16),
        ("latency_s > fast", "latency_s is a number; fast is not", 13),
        ("cmd == 3", "cmd is a command name; 3 is not", 8),
        ("cmd != 22", "cmd is a command name; 22 is not", 8),
        ("cmd > 5", "cmd is a command name; 5 is not", 7),
        ("cmd in {22}", "cmd is a command name; 22 is not", 9),
        ("cmd in {1..3}", "cmd is a command name; 1..3 is not", 9),
        ("raw == 0x12", "raw is a byte string; 0x12 is not (e.g. 124c01 or 12:4c:01)", 8),
        ("raw contains 1", "raw is a byte string; 1 is not (e.g. 124c01 or 12:4c:01)", 14),
        ('raw contains "abc"', 'raw is a byte string; "abc" is not (e.g. 124c01 or 12:4c:01)', 14),
        ("raw in {00 x}", "raw is a byte string; x is not (e.g. 124c01 or 12:4c:01)", 12),
        ("data == 0g", "data is a byte string; 0g is not (e.g. 124c01 or 12:4c:01)", 9),
        ("malformed == true", "malformed is a string; true is not", 14),
        ("response_in contains \"7\"", 'response_in is a list of numbers; "7" is not a number', 22),
        ("response_in == x", "response_in is a list of numbers; x is not a number", 16),
        ("findings contains 3", "findings is a list of rule ids; 3 is not a rule id", 19),
        ("status_flags contains 4", "status_flags is a list of status flags; 4 is not a status flag", 23),
        ("finding.severity >= 1", "finding.severity is a list of severities; 1 is not a severity", 21),
        ("fields.servo_id == x", "fields.servo_id is a number; x is not", 20),
        ("units.voltage_v < low", "units.voltage_v is a number; low is not", 19),
        ("clockwise == 1", "clockwise is a boolean; 1 is not", 14),
        ("data_name == 33", "data_name is a string; 33 is not", 14),
        ("servo contains 3", "servo is a number; 'contains' needs a string or a list", 7),
        ("checksum_ok contains true", "checksum_ok is a boolean; 'contains' needs a string or a list", 13),
        ("servo == " + "x" * 500, f"servo is a number; {'x' * 21}... is not", 10),
    ],
)
def test_a_value_of_the_wrong_type_is_an_error(text: str, message: str, column: int) -> None:
    e = error(text)
    assert (e.message, e.column) == (message, column)


@pytest.mark.parametrize(
    "text, message, column",
    [
        ("cmd == pingg", "unknown command name 'pingg'; did you mean 'ping'?", 8),
        ("cmd != read_postion", "unknown command name 'read_postion'; did you mean 'read_position'?", 8),
        ('cmd == "read position"', "unknown command name 'read position'; did you mean 'read_position'?", 8),
        ("cmd in {ping pongg}", "unknown command name 'pongg'; did you mean 'ping'?", 14),
        ("cmd == zzzzzz", "unknown command name 'zzzzzz'", 8),
        ('cmd == ""', "unknown command name ''", 8),
        ("findings contains resp.mising", "unknown rule id 'resp.mising'; did you mean 'resp.missing'?", 19),
        ("findings == frame", "unknown rule id 'frame'", 13),
        ("status_flags contains stal", "unknown status flag 'stal'; did you mean 'stall'?", 23),
        ("status_flags contains hot", "unknown status flag 'hot' (one of executing, execution_error, stall, "
         "overvoltage, undervoltage, overcurrent, overpower, overtemperature)", 23),
        ("units.status_flags == overheat", "unknown status flag 'overheat'; did you mean 'overcurrent'?", 23),
        ("dir == sideways", "unknown direction 'sideways' (one of command, response)", 8),
        ("dir == commands", "unknown direction 'commands'; did you mean 'command'?", 8),
        ("type == frames", "unknown record type 'frames'; did you mean 'frame'?", 9),
        ("type == finding", "unknown record type 'finding' (one of frame, junk)", 9),
        ("reason == nois", "unknown junk reason 'nois'; did you mean 'noise'?", 11),
        ("reason in {noise, header}", "unknown junk reason 'header'; did you mean 'false_header'?", 19),
        ("reason == x", "unknown junk reason 'x' (one of noise, false_header, capture_start, capture_end)", 11),
        ("finding.severity == warn", "unknown severity 'warn'; did you mean 'warning'?", 21),
        ("finding.severity >= fatal", "unknown severity 'fatal' (one of info, warning, error)", 21),
        ("finding.severity in {info errors}", "unknown severity 'errors'; did you mean 'error'?", 27),
    ],
)
def test_a_name_that_is_none_of_its_kind_is_an_error(text: str, message: str, column: int) -> None:
    e = error(text)
    assert (e.message, e.column) == (message, column)


def test_rule_ids_are_read_as_a_filter_compiles(monkeypatch) -> None:
    from analyzer import rules

    with pytest.raises(FilterError, match="unknown rule id 'test.added'"):
        compile_filter("findings contains test.added")
    monkeypatch.setitem(rules.RULES, "test.added", rules.RULES["resp.missing"])
    assert compile_filter("findings contains test.added")({"findings": ["test.added"]})


@pytest.mark.parametrize(
    "text, record",
    [
        ("dir == response", {"dir": "response"}),
        ("dir == command", {"dir": "command"}),
        ("type == frame || type == junk", {"type": "junk"}),
        ("servo in {1..3}", {"servo": 2}),
        ("status_flags contains stall", {"units": {"status_flags": ["stall"]}}),
        ("findings contains resp.missing", {"findings": ["resp.missing"]}),
        ("raw contains 0012", {"raw": "120012"}),
        ("raw contains ff", {"raw": "00ff"}),
        ("cmd == unknown", {"cmd": "unknown"}),
        ("cmd in {ping sync board_power}", {"cmd": "sync"}),
        ('cmd == "read_position"', {"cmd": "read_position"}),
        ("cmd contains monitor", {"cmd": "data_monitor"}),
        ("cmd < e", {"cmd": "damping"}),
        ("cmd >= read", {"cmd": "stop"}),
        ("reason == noise || reason == false_header || reason == capture_start", {"reason": "capture_start"}),
        ("malformed == x", {"malformed": "x"}),
        ("malformed contains 2", {"malformed": "content of 2 bytes"}),
        ("latency_s > 1e-3", {"latency_s": 0.002}),
        ("t > 0", {"t": 0.5}),
        ("checksum_ok == false", {"checksum_ok": False}),
        ("response_in contains 7", {"response_in": [5, 7]}),
        ("finding.severity >= warning", {"finding.severity": ["info", "error"]}),
        ("finding.severity in {info error}", {"finding.severity": ["info"]}),
        ("finding.severity contains error", {"finding.severity": ["warning", "error"]}),
        ("no_data == true", {"units": {"no_data": True}}),
        ("baud == 115200", {"units": {"baud": 115200}}),
        ("data_name == baud_rate", {"units": {"data_name": "baud_rate"}}),
        ("fields.cmd == 22", {"fields": {"cmd": 22}}),
        ("fields.length > 3", {"fields": {"length": 4}}),
        ("data contains 00", {"fields": {"data": "0100"}}),
        ("records", {"units": {"records": [{"servo_id": 1}]}}),
        ("records contains x", {"units": {"records": ["x"]}}),  # records has no one kind: any value is taken
        ("mode_name == hold", {"units": {"mode_name": "hold"}}),
        ("units.status_flags contains overtemperature", {"units": {"status_flags": ["overtemperature"]}}),
    ],
)
def test_values_of_the_right_type_are_accepted(text: str, record: dict) -> None:
    """Accepted: compiled with the CLI's names, and selecting a record that holds such a value (and not one without)."""
    predicate = compile_filter(text, field_names())
    assert predicate(record) is True
    assert predicate({}) is False


def test_every_field_and_unit_has_a_kind() -> None:
    from analyzer.filters import _tables

    bare, fields, units = _tables()
    assert set(bare) == field_names() | set(RECORD_KEYS)
    assert set(units) == UNIT_KEYS
    # Only the nested sync records have no one kind; everything else can be checked.
    assert [name for name, kind in bare.items() if kind is None] == ["records"]
    assert units["temperature_c"] == units["position_deg"] == fields["position"] == RECORD_KEYS["servo"]
    assert units["status_flags"].names == STATUS_BITS and fields["data"] == RECORD_KEYS["raw"]
    assert units["no_data"] == units["clockwise"] == RECORD_KEYS["checksum_ok"]


@pytest.mark.parametrize(
    "text, expected",
    [
        ("position == 2991", {"response"}),
        ("fields.position == 2991", {"response"}),
        ("units.position == 2991", set()),
        ("units.position_deg > 299", {"response"}),
        ("fields.position_deg > 299", set()),
        ("fields.servo_id == 0", {"command"}),
        ("data_name == power", {"response"}),
        # Top-level keys come first, then fields, then units.
        ("servo == 99", set()),
        ("units.servo == 99", {"linked"}),
        # The containers themselves are never top-level names.
        ("fields == 1", {"linked"}),
        ("fields.fields == 1", {"linked"}),
    ],
)
def test_name_lookup(text: str, expected: set[str]) -> None:
    assert selected(text) == expected


@pytest.mark.parametrize(
    "text",
    ["position == 1", "position != 1", "position < 1", "position >= 1",
     "status_flags contains stall", "position in {1..9999}", "units.nothing == 1", "fields.nothing != 1",
     "nothing.deep == 1", "findings == bus.junk", "findings != bus.junk"],
)
def test_missing_field_is_false(text: str) -> None:
    assert not compile_filter(text)(JUNK)


@pytest.mark.parametrize(
    "text, expected",
    [
        ("frame", {"command", "response", "linked"}),
        ("junk", {"junk"}),
        ("command", {"command", "linked"}),
        ("response", {"response"}),
        ("finding", {"response"}),
        ("!frame", {"junk"}),
        ("!junk", {"command", "response", "linked"}),
        ("!command", {"response", "junk"}),
        ("!finding", {"command", "junk", "linked"}),
    ],
)
def test_record_tests(text: str, expected: set[str]) -> None:
    assert selected(text) == expected


@pytest.mark.parametrize(
    "text, expected",
    [
        ("checksum_ok", {"command", "linked"}),
        ("!checksum_ok", {"response"}),
        ("not checksum_ok", {"response"}),
        ("!!checksum_ok", {"command", "linked"}),
        ("!(checksum_ok)", {"response"}),
        # Booleans: true, and !x present and false. Any other name: present (a list: not empty), as
        # in Wireshark; servo 0 is a servo.
        ("malformed", {"response"}),
        ("!malformed", {"command", "junk", "linked"}),
        ("truncated", set()),
        ("!truncated", {"command", "response"}),
        ("findings", {"response"}),
        ("!findings", {"command", "junk", "linked"}),
        ("!reason", {"command", "response", "linked"}),
        ("voltage_v", {"response"}),
        ("servo", {"command", "response", "linked"}),
        ("!servo", {"junk"}),
    ],
)
def test_bare_names(text: str, expected: set[str]) -> None:
    assert selected(text) == expected


@pytest.mark.parametrize(
    "text, expected",
    [
        ("!(servo == 3)", {"command", "junk", "linked"}),
        ("not servo == 3", {"command", "junk", "linked"}),
        ("!servo == 3", {"command", "junk", "linked"}),
        ("!(frame && checksum_ok)", {"response", "junk"}),
        ("!(!checksum_ok || junk)", {"command", "linked"}),
    ],
)
def test_not(text: str, expected: set[str]) -> None:
    assert selected(text) == expected


@pytest.mark.parametrize(
    "text, expected",
    [
        ("servo == 3 && response", {"response"}),
        ("servo == 3 and command", set()),
        ("servo == 3 || junk", {"response", "junk"}),
        ("servo == 3 or junk", {"response", "junk"}),
        # && binds tighter than ||.
        ("junk || servo == 3 && command", {"junk"}),
        ("junk or servo == 0 and command", {"junk", "command"}),
        ("servo == 0 && command || junk", {"command", "junk"}),
        ("(junk || servo == 3) && command", set()),
        ("junk || (servo == 0 && command)", {"junk", "command"}),
        ("((junk))", {"junk"}),
        ("!junk && !command", {"response"}),
        ("not junk and not command", {"response"}),
        ("command && servo == 0 && checksum_ok", {"command"}),
        ("junk || response || servo < 0", {"junk", "response", "linked"}),
    ],
)
def test_logic_and_precedence(text: str, expected: set[str]) -> None:
    assert selected(text) == expected


@pytest.mark.parametrize(
    "text, expected",
    [
        ("servo in {1 2 3}", {"response"}),
        ("servo in {1, 2, 3}", {"response"}),
        ("servo in {1,2,3}", {"response"}),
        ("servo in {0..3}", {"command", "response"}),
        ("servo in {1..3}", {"response"}),
        ("servo in {-5..-1}", {"linked"}),
        ("servo in {-2 1..3}", {"response", "linked"}),
        ("servo in {0x0..0x1, 3}", {"command", "response"}),
        ("temperature_c in {30..31}", {"response"}),
        ("temperature_c in {30.5}", {"response"}),
        ("servo in {4..9}", set()),
        ("cmd in {read_position, \"data_monitor\"}", {"command", "response", "linked"}),
        ("reason in {noise}", {"junk"}),
        ("response_in in {6..7}", {"linked"}),
        ("response_in in {4 6}", set()),
        ("findings in {frame.checksum}", {"response"}),
        ("!(servo in {0 3})", {"junk", "linked"}),
    ],
)
def test_sets_and_ranges(text: str, expected: set[str]) -> None:
    assert selected(text) == expected


@pytest.mark.parametrize(
    "text, expected",
    [
        ("status_flags contains stall", {"response"}),
        ("status_flags contains overtemperature", set()),
        ('findings contains "frame.checksum"', {"response"}),
        ("findings contains frame.checksum", {"response"}),
        ("findings contains frame.length", set()),
        ("response_in contains 7", {"linked"}),
        ("response_in contains 6", set()),
        ("cmd contains monitor", {"command", "response"}),
        ('cmd contains "_"', {"command", "response", "linked"}),
        ("raw contains 4c16", {"command"}),
        ("raw contains 0075", {"command"}),
        ("raw contains ff", {"junk"}),
        ("raw contains FF", {"junk"}),
        ("name contains \"\\\"left\\\"\"", {"response"}),
    ],
)
def test_contains(text: str, expected: set[str]) -> None:
    assert selected(text) == expected


@pytest.mark.parametrize(
    "text, expected",
    [
        (r'name == "arm \"left\""', {"response"}),
        (r'malformed == "short\\content"', set()),
        ('malformed == "short content"', {"response"}),
        ('cmd == "read_position"', {"linked"}),
        ('malformed == ""', set()),
        ('cmd contains ""', {"command", "response", "linked"}),
        ('name == "and"', set()),
    ],
)
def test_strings(text: str, expected: set[str]) -> None:
    assert selected(text) == expected


def test_backslash_escape_is_decoded() -> None:
    assert compile_filter(r'malformed == "a\\b"')({"malformed": "a\\b"})
    assert compile_filter(r'malformed == "a\"b"')({"malformed": 'a"b'})


@pytest.mark.parametrize(
    "text, expected",
    [
        # As Wireshark writes bytes: hex of any case, alone or apart by : - or ., quoted or not.
        ("raw == 124C16010075", {"command"}),
        ("raw == 124c16010075", {"command"}),
        ("raw == 12:4c:16:01:00:75", {"command"}),
        ("raw == 12-4C-16-01-00-75", {"command"}),
        ("raw == 12.4c.16.01.00.75", {"command"}),
        ('raw == "12:4C:16:01:00:75"', {"command"}),
        ("raw eq FF00", {"junk"}),
        ("raw == 0012", set()),  # digits alone are bytes too, not the number 12
        ("raw != FF00", {"command", "response"}),
        ("raw contains 4C16", {"command"}),
        ("raw contains 4c:16", {"command"}),
        ("raw contains 00", {"command", "response", "junk"}),
        ("raw contains 1c16", {"response"}),
        ("raw in {FF:00 12:4C:16:01:00:75}", {"command", "junk"}),
        ("raw > 12", {"command", "junk"}),  # bytes order: 12 4c... and ff 00 after 12, 05 1c... before
        ("raw < 12", {"response"}),
        # Byte-aligned: never across a nibble boundary.
        ("raw contains 24c1", set()),  # 1|24c1|6...: inside, from a byte's second digit
        ("raw contains c160", set()),
        ("raw contains 0100", {"command"}),
    ],
)
def test_bytes_compare_as_bytes(text: str, expected: set[str]) -> None:
    assert selected(text) == expected


def test_a_bytes_field_of_the_field_table_compares_as_bytes() -> None:
    user_data = {"type": "frame", "fields": {"data": "0a0b0c"}}
    for text in ("data == 0A0B0C", "data == 0a:0b:0c", "data contains 0B", "data contains 0b0c"):
        assert compile_filter(text, field_names())(user_data), text
    assert not compile_filter("data contains a0b0", field_names())(user_data)


def test_predicate_returns_bool() -> None:
    for text in ["servo", "servo && cmd", "findings || junk", "!malformed", "raw contains ff"]:
        for record in RECORDS.values():
            assert type(compile_filter(text)(record)) is bool


@pytest.mark.parametrize(
    "text, message, column",
    [
        ("", "empty filter", 1),
        ("   ", "empty filter", 1),
        ("servo ==", "expected a value after '=='", 9),
        ("servo == ", "expected a value after '=='", 10),
        ("servo == )", "expected a value after '==', found ')'", 10),
        ("servo == and", "expected a value after '==', found 'and'", 10),
        ("servo contains", "expected a value after 'contains'", 15),
        ("servo &&", "expected a test after '&&'", 9),
        ("servo || or", "expected a test after '||', found 'or'", 10),
        ("!", "expected a test after '!'", 2),
        ("not", "expected a test after 'not'", 4),
        ("()", "expected a test after '(', found ')'", 2),
        ("== 3", "expected a test, found '=='", 1),
        ("3 == servo", "expected a test, found '3'", 1),
        ("true", "expected a test, found 'true'", 1),
        ('"servo" == 3', "expected a test, found '\"servo\"'", 1),
        ("(servo == 3", "unclosed '('", 1),
        ("junk || ((servo == 3)", "unclosed '('", 9),
        ("servo == 3)", "unmatched ')'", 11),
        ("(servo == 3))", "unmatched ')'", 13),
        ("(servo == 3 cmd)", "expected '&&', '||' or ')', found 'cmd'", 13),
        ("servo == 3 cmd", "expected '&&', '||' or end of filter, found 'cmd'", 12),
        ("servo 3", "expected '&&', '||' or end of filter, found '3'", 7),
        ("servo = 3", "unknown operator '='; did you mean '=='?", 7),
        ("servo === 3", "unknown operator '='; did you mean '=='?", 9),
        ("junk & frame", "unknown operator '&'; did you mean '&&'?", 6),
        ("junk | frame", "unknown operator '|'; did you mean '||'?", 6),
        ("servo ~ 3", "unexpected character '~'", 7),
        ("servo == - 3", "unexpected character '-'", 10),
        ('cmd == "abc', "unterminated string", 8),
        ('cmd == "abc\\"', "unterminated string", 8),
        ('cmd == "abc\\', "unterminated string", 8),
        ('cmd == "a\\nb"', "invalid escape '\\n'; only \\\" and \\\\ are allowed", 10),
        ("servo in 3", "expected '{' after 'in', found '3'", 10),
        ("servo in", "expected '{' after 'in'", 9),
        ("servo in {", "expected a value after '{'", 11),
        ("servo in {}", "expected a value after '{', found '}'", 11),
        ("servo in {1 2", "unclosed '{'", 10),
        ("servo in {1,}", "expected a value after ',', found '}'", 13),
        ("servo in {1 (}", "expected a value, found '('", 13),
        ("servo in {1..}", "expected a value after '..', found '}'", 14),
        ("servo in {a..3}", "range bounds must be numbers", 11),
        ("servo in {1..true}", "range bounds must be numbers", 14),
        ("servo in {5..1}", "empty range '5..1'", 11),
        ("frame == 1", "'frame' is a record test and cannot be compared", 7),
        ("junk contains x", "'junk' is a record test and cannot be compared", 6),
        ("command in {1}", "'command' is a record test and cannot be compared", 9),
    ],
)
def test_syntax_errors(text: str, message: str, column: int) -> None:
    e = error(text)
    assert (e.message, e.column) == (message, column)
    assert str(e) == f"at column {column}: '{text}': {message}"


def test_error_is_a_value_error() -> None:
    assert isinstance(error("servo =="), ValueError)


KNOWN = ["servo_id", "voltage", "position", "status", "voltage_v", "position_deg", "status_flags"]


@pytest.mark.parametrize(
    "text, message, column",
    [
        ("postion > 3", "unknown field 'postion'; did you mean 'position'?", 1),
        ("junk || voltag == 1", "unknown field 'voltag'; did you mean 'voltage'?", 9),
        ("frame && status_flag contains stall", "unknown field 'status_flag'; did you mean 'status_flags'?", 10),
        ("fields.postion == 1", "unknown field 'fields.postion'; did you mean 'fields.position'?", 1),
        ("units.voltage_vv > 7", "unknown field 'units.voltage_vv'; did you mean 'units.voltage_v'?", 1),
        ("chksum_ok", "unknown field 'chksum_ok'; did you mean 'checksum_ok'?", 1),
        ("!respons", "unknown field 'respons'; did you mean 'response'?", 2),
        ("zzzz == 1", "unknown field 'zzzz'", 1),
    ],
)
def test_unknown_fields(text: str, message: str, column: int) -> None:
    e = error(text, KNOWN)
    assert (e.message, e.column) == (message, column)


@pytest.mark.parametrize(
    "text, record",
    [
        ("position > 3", {"fields": {"position": 4}}),
        ("fields.position > 3", {"fields": {"position": 4}}),
        ("units.voltage_v > 7", {"units": {"voltage_v": 7.5}}),
        ("servo == 1 && cmd == read_position && checksum_ok",
         {"servo": 1, "cmd": "read_position", "checksum_ok": True}),
        ("type == frame && n > 1 && t < 1 && t_end < 1 && dir == command && cmd_id == 1",
         {"type": "frame", "n": 2, "t": 0.5, "t_end": 0.6, "dir": "command", "cmd_id": 1}),
        ("length > 1 && raw contains 00 && truncated && malformed && documented",
         {"length": 2, "raw": "0012", "truncated": True, "malformed": "short", "documented": True}),
        ("reason == noise || channel == 1 || findings contains resp.missing", {"channel": 1}),
        ("request_in == 1 || response_in contains 1 || latency_s > 0", {"latency_s": 0.001}),
        ("frame || junk || command || response || finding", {"dir": "response"}),
    ],
)
def test_known_names_are_accepted(text: str, record: dict) -> None:
    """Accepted with `known_fields`: compiled, and each name read from the record as without them."""
    predicate = compile_filter(text, KNOWN)
    assert predicate(record) is True and compile_filter(text)(record) is True
    assert predicate({}) is False


def test_names_are_not_checked_without_known_fields() -> None:
    assert not compile_filter("postion > 3")(RESPONSE)


def test_known_fields_accepts_any_iterable() -> None:
    assert compile_filter("position > 3", iter(KNOWN))(RESPONSE)


def terms(op: str, n: int) -> str:
    return f" {op} ".join(f"servo == {i}" for i in range(n))


@pytest.mark.parametrize("n", [4, 1000, 10_000])
def test_long_chains_evaluate_without_recursion(n):
    assert selected(terms("||", n)) == {"command", "response"}
    assert selected(" || ".join(["junk"] * n + ["servo == 3"])) == {"junk", "response"}
    assert selected(" && ".join(["frame"] * n)) == {"command", "response", "linked"}
    assert selected(" && ".join(["frame"] * n + ["junk"])) == set()
    assert selected(" or ".join(f"servo == {i} and command" for i in range(n))) == {"command"}
    assert selected("!(" + terms("||", n) + ")") == {"junk", "linked"}


@pytest.mark.parametrize("n", [1, 2, 9_999, 10_000])
def test_a_chain_of_nots_of_any_length(n):
    assert selected("!" * n + "junk") == ({"junk"} if n % 2 == 0 else {"command", "response", "linked"})
    assert selected("not " * n + "checksum_ok") == ({"command", "linked"} if n % 2 == 0 else {"response"})


def test_parentheses_nest_up_to_the_limit():
    depth = MAX_NESTING
    assert selected("(" * depth + "junk" + ")" * depth) == {"junk"}
    assert selected("(!" * depth + "junk" + ")" * depth) == {"junk"}
    inner = "junk"
    for i in range(depth):
        inner = f"(servo == {i} || {inner}) && !servo == -2"
    assert selected(inner) == {"junk", "command", "response"}


@pytest.mark.parametrize(
    "text, column",
    [
        ("(" * (MAX_NESTING + 1) + "frame" + ")" * (MAX_NESTING + 1), MAX_NESTING + 1),
        ("(" * 5000 + "frame" + ")" * 5000, MAX_NESTING + 1),
        ("junk || " + "(!" * 5000 + "frame", 8 + 2 * MAX_NESTING + 1),
    ],
)
def test_a_filter_nested_too_deeply_is_an_error(text, column):
    e = error(text)
    assert e.message == f"the filter nests too deeply (more than {MAX_NESTING} parentheses)"
    assert e.column == column


@pytest.mark.parametrize(
    "text, expected",
    [
        # Integers are exact, however they are written, up to the largest float.
        ("servo < " + "9" * 300, {"command", "response", "linked"}),
        ("servo == " + "0" * 5000 + "3", {"response"}),
        ("servo > -" + "9" * 300, {"command", "response", "linked"}),
        ("servo < 0x" + "f" * 200, {"command", "response", "linked"}),
        ("latency_s < " + "1" * 300, {"response"}),
        ("latency_s > 1e-999", {"response"}),
        ("voltage_v < 1e308", {"response"}),
        # Past a float's digits, a number is still itself: 3.0000000000000000000000001 is not 3.
        ("n == 3.0000000000000000000000001", set()),
        ("n < 3.0000000000000000000000001", {"command", "linked"}),
        ("n > 2.9999999999999999999999999", {"command", "response", "junk", "linked"}),
        ("n in {3.0000000000000000000000001, 4}", {"junk"}),
        ("latency_s > 0.0076999999999999999999999999", {"response"}),
        ("n == 3.0", {"command", "linked"}),  # a whole number however it is written
        ("n == 0.3e1", {"command", "linked"}),
        ("t == 0.0123", {"command"}),  # a float as a record prints it
        ("servo == 1e23", set()),
    ],
)
def test_large_numbers_compare_exactly(text, expected):
    assert selected(text) == expected


@pytest.mark.parametrize(
    "number",
    ["9" * 310, "9" * 5000, "-" + "9" * 5000, "1" + "0" * 309, "0x" + "f" * 5000, "0x1" + "0" * 256,
     "1e999", "-1e999", "1.0e99999999999999999999", "1" * 400 + ".5", "1.8e308"],
)
def test_a_number_beyond_a_float_is_an_error(number):
    e = error(f"servo == 1 || servo < {number}")
    assert e.message.startswith("number '")
    assert e.message.endswith("' is out of range (at most about 1.8e308)")
    assert len(e.message) < 80
    assert e.column == 23


def test_an_error_shows_the_filter_around_its_column():
    head = terms("||", 1000)
    text = f"{head} || servo = 3 || {head}"
    e = error(text)
    assert e.column == len(head) + 11
    shown = str(e)
    assert shown.startswith(f"at column {e.column}: '...")
    assert shown.endswith("...': unknown operator '='; did you mean '=='?")
    window = shown.split("'")[1]
    assert "servo = 3" in window and len(window) == EXCERPT + 6
    assert text[e.column - 1 - EXCERPT // 4 : e.column - 1 + EXCERPT * 3 // 4] == window[3:-3]


def test_an_error_near_an_end_shows_the_end():
    text = terms("||", 1000)
    for bad, column in [(text + " ||", len(text) + 4), ("||" + text, 1)]:
        shown = str(error(bad))
        window = shown.split("'")[1]
        assert len(window) == EXCERPT + 3
        assert window.endswith("||") if column > 1 else window.startswith("||")


@pytest.mark.parametrize(
    "text, known, message",
    [
        ("servo == 1 \x01", None, "unexpected character '\\x01'"),
        ('"a\nb" == 1', None, "expected a test, found '\"a\\nb\"'"),
        ("servo == 1 " + "z" * 5000, None, f"expected '&&', '||' or end of filter, found '{'z' * 21}...'"),
        ("z" * 5000, KNOWN, f"unknown field '{'z' * 21}...'"),
        ("servo in {1.." + "5" * 300 + " 7.." + "0" * 300 + "}", None, "empty range '7..000000000000000000...'"),
    ],
)
def test_messages_quote_a_short_printable_piece(text, known, message):
    e = error(text, known)
    assert e.message == message
    assert "\n" not in str(e) and len(str(e)) < 200


# Through the real command line. One argument may hold at most 128 KiB (Linux's MAX_ARG_STRLEN).
POLLING = "captures/polling.pcapng"


@pytest.mark.parametrize("text", ["raw == 124C01010161", "raw == 12:4c:01:01:01:61", "raw contains 4C:01:01:01"])
def test_cli_finds_a_frame_by_its_bytes_in_any_writing(cli, text):
    """The ping of frame 1, as Wireshark would be asked for it (the hex of the records is lowercase)."""
    result = cli("decode", "captures/compliant.pcapng", "-Y", text, "-T", "fields", "-e", "n")
    assert result.returncode == 0, result.stderr
    assert result.stdout == cli("decode", "captures/compliant.pcapng", "-Y", "raw == 124c01010161",
                                "-T", "fields", "-e", "n").stdout
    assert result.stdout.split()[:1] == [b"1"]


@pytest.mark.parametrize("text", ["||".join(["servo==1"] * 10_000), "&&".join(["servo==1"] * 10_000),
                                  "!" * 10_000 + "!(servo != 1)", "||".join(["servo==1&&frame"] * 5_000)])
def test_cli_decodes_with_a_filter_of_10000_terms(cli, text):
    result = cli("decode", POLLING, "-Y", text)
    assert result.returncode == 0, result.stderr
    assert result.stdout == cli("decode", POLLING, "-Y", "servo == 1").stdout
    assert result.stdout.count(b"\n") > 5


@pytest.mark.parametrize(
    "text, expect",
    [
        ("servo == " + "9" * 5000, "number '999999999999999999999...' is out of range"),
        ("servo < 0x" + "f" * 5000, "number '0xfffffffffffffffffff...' is out of range"),
        ("latency_s < 1e999", "number '1e999' is out of range"),
        ("(" * 3000 + "frame" + ")" * 3000, "at column 101: '...((((("),
        ("servo == 1 ||" * 4000 + " servo = 3" + " || servo == 1" * 4000,
         "at column 52008: '...servo == 1 || servo = 3 || servo == 1"),
        ("servo == 1\n&& cmd = ping", "at column 19: 'servo == 1\\n&& cmd = ping': unknown operator '='"),
    ],
)
def test_cli_bad_filter_is_one_short_line(cli, text, expect):
    line = one_error_line(cli("decode", POLLING, "-Y", text))
    assert line.startswith("servoshark: error: bad filter at column ")
    assert expect in line
    assert len(line) < 250


@pytest.mark.parametrize(
    "text, expected",
    [
        # A comparison on a list holds when it holds for one of its elements; != when it holds for all.
        ("findings == frame.checksum", {"response"}),
        ("findings != frame.checksum", set()),
        ("findings != bus.junk", {"response"}),
        ("!(findings == frame.checksum)", {"command", "junk", "linked"}),
        ("response_in == 7", {"linked"}),
        ("response_in != 7", set()),
        ("response_in != 6", {"linked"}),
        ("response_in > 6", {"linked"}),
        ("response_in <= 4", set()),
        ("status_flags == stall", {"response"}),
        ("status_flags != stall", set()),
    ],
)
def test_a_comparison_on_a_list_is_on_its_elements(text: str, expected: set[str]) -> None:
    assert selected(text) == expected


SEVERE = {"type": "frame", "findings": ["frame.checksum", "resp.failure"], "finding.severity": ["error", "warning"]}
MILD = {"type": "frame", "findings": ["config.changed"], "finding.severity": ["info"]}
CLEAN = {"type": "frame", "findings": [], "finding.severity": []}


@pytest.mark.parametrize(
    "text, expected",
    [
        ("finding.severity >= warning", {"severe"}),
        ("finding.severity > warning", {"severe"}),
        ("finding.severity >= info", {"severe", "mild"}),
        ("finding.severity > error", set()),
        ("finding.severity < warning", {"mild"}),
        ("finding.severity <= error", {"severe", "mild"}),
        ("finding.severity ge warning", {"severe"}),
        ("finding.severity == warning", {"severe"}),
        ("finding.severity != error", {"mild"}),
        ("finding.severity != info", {"severe"}),
        ("finding.severity in {info warning}", {"severe", "mild"}),
        ("finding.severity contains info", {"mild"}),
        ("finding.severity", {"severe", "mild"}),
        ("!finding.severity", {"clean", "plain"}),  # no severities: none there
        ("!(finding.severity >= warning)", {"mild", "clean", "plain"}),
        ("finding.severity >= warning && findings contains resp.failure", {"severe"}),
    ],
)
def test_finding_severity_is_ordered_and_any_of(text: str, expected: set[str]) -> None:
    records = {"severe": SEVERE, "mild": MILD, "clean": CLEAN, "plain": COMMAND}
    predicate = compile_filter(text, field_names())
    assert {name for name, r in records.items() if predicate(r)} == expected


def fits(kind, value) -> bool:
    if value is None:
        return True
    if kind.many:
        return type(value) is list and all(fits(replace(kind, many=False), e) for e in value)
    return type(value) in kind.types and (kind.names is None or value in kind.names)


@pytest.mark.parametrize("path", sorted(p.name for p in (ROOT / "captures").iterdir()
                                        if p.suffix in (".txt", ".pcapng", ".bin", ".csv")))
def test_every_record_of_the_captures_fits_the_kinds(path: str) -> None:
    """The kinds are derived or, for the record keys, written down: what decoding gives must fit them."""
    from analyzer.analysis import analyze
    from analyzer.filters import _tables
    from analyzer.output.records import filter_record
    from analyzer.pipeline import decode
    from analyzer.sources import open_capture

    _, fields, units = _tables()
    checked = 0
    for ev in analyze(decode(open_capture(str(ROOT / "captures" / path)).chunks)):
        rec = filter_record(ev)
        for key, value in rec.items():
            if key not in ("fields", "units"):
                assert fits(RECORD_KEYS[key], value), (key, value)
        for table, values in ((fields, rec.get("fields", {})), (units, rec.get("units", {}))):
            for key, value in values.items():
                assert table[key] is None or fits(table[key], value), (key, value)
                checked += 1
    assert checked


def test_the_filters_view_adds_severities_and_the_output_does_not() -> None:
    from analyzer.analysis import analyze
    from analyzer.output.records import filter_record, record
    from analyzer.pipeline import decode
    from analyzer.sources import open_capture

    seen = 0
    for ev in analyze(decode(open_capture("captures/misbehaving.pcapng").chunks)):
        shown, view = record(ev), filter_record(ev)
        assert "finding.severity" not in shown
        assert view == {**shown, "finding.severity": [f.severity for f in ev.findings]}
        seen += bool(ev.findings)
    assert seen > 10


def decoded(cli, *args: str) -> list[dict]:
    """The frame and junk records of a jsonl decode, each with the severities of the findings after it."""
    result = cli("decode", "--format", "jsonl", *args)
    assert result.returncode == 0, result.stderr
    out: list[dict] = []
    for line in result.stdout.decode().splitlines():
        rec = json.loads(line)
        if rec["type"] == "finding":
            out[-1]["severities"].append(rec["severity"])
        else:
            out.append({**rec, "severities": []})
    return out


MISBEHAVING = "captures/misbehaving.pcapng"
RANK = {"info": 0, "warning": 1, "error": 2}


@pytest.mark.parametrize("rules", [[], ["--rule", "frame.checksum=info", "--rule", "resp.failure=error",
                                        "--rule", "bus.junk=off"]])
@pytest.mark.parametrize(
    "text, keep",
    [
        ("finding.severity >= warning", lambda s: any(RANK[x] >= 1 for x in s)),
        ("finding.severity == error", lambda s: "error" in s),
        ("finding.severity < warning", lambda s: "info" in s),
        ("finding.severity != error", lambda s: s and "error" not in s),
        ("!finding.severity", lambda s: not s),
    ],
)
def test_cli_filters_by_the_severities_the_findings_have(cli, rules, text, keep):
    everything = decoded(cli, MISBEHAVING, *rules)
    expected = [r["n"] for r in everything if keep(r["severities"])]
    shown = decoded(cli, MISBEHAVING, *rules, "-Y", text)
    assert [r["n"] for r in shown] == expected
    assert 0 < len(expected) < len(everything)
    assert all("finding.severity" not in r for r in shown)
    assert [r for r in everything if r["n"] in expected] == shown


def test_cli_severity_follows_rule_levels(cli):
    # frame.checksum is an error by default; made info, its frame is not an error any more.
    default = decoded(cli, MISBEHAVING, "-Y", "findings contains frame.checksum && finding.severity == error")
    lowered = decoded(cli, MISBEHAVING, "--rule", "frame.checksum=info", "-Y",
                      "findings contains frame.checksum && finding.severity == error")
    assert len(default) == 1 and lowered == []


@pytest.mark.parametrize(
    "text, expect",
    [
        ("servo == abc", "at column 10: 'servo == abc': servo is a number; abc is not"),
        ("checksum_ok == 1", "at column 16: 'checksum_ok == 1': checksum_ok is a boolean; 1 is not"),
        ("latency_s > fast", "latency_s is a number; fast is not"),
        ("cmd == 3", "cmd is a command name; 3 is not"),
        ("cmd == pingg", "unknown command name 'pingg'; did you mean 'ping'?"),
        ("findings contains resp.mising", "unknown rule id 'resp.mising'; did you mean 'resp.missing'?"),
        ("status_flags contains stal", "unknown status flag 'stal'; did you mean 'stall'?"),
        ("dir == sideways", "unknown direction 'sideways' (one of command, response)"),
        ("type == frames", "unknown record type 'frames'; did you mean 'frame'?"),
        ("reason == nois", "unknown junk reason 'nois'; did you mean 'noise'?"),
        ("finding.severity >= warn", "unknown severity 'warn'; did you mean 'warning'?"),
        ("finding.sevrity >= warning", "unknown field 'finding.sevrity'; did you mean 'finding.severity'?"),
    ],
)
def test_cli_rejects_what_wireshark_rejects(cli, text, expect):
    line = one_error_line(cli("decode", POLLING, "-Y", text))
    assert line.startswith("servoshark: error: bad filter at column ") and line.endswith(expect)
