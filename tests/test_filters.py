from __future__ import annotations

import pytest

from analyzer.filters import EXCERPT, MAX_NESTING, FilterError, compile_filter

from conftest import one_error_line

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
        # Bools and numbers never equal each other, whatever Python thinks.
        ("checksum_ok == 1", set()),
        ("checksum_ok == 0", set()),
        ("checksum_ok in {1}", set()),
        ("checksum_ok in {true}", {"command", "linked"}),
        ("servo == true", set()),
        ("servo in {false}", set()),
    ],
)
def test_booleans(text: str, expected: set[str]) -> None:
    assert selected(text) == expected


@pytest.mark.parametrize(
    "text, expected",
    [
        ("cmd == 22", set()),
        ("cmd != 22", set()),
        ("cmd > 5", set()),
        ("servo > abc", set()),
        ("servo == \"3\"", set()),
        ("findings == \"frame.checksum\"", set()),
        ("malformed != x", {"response"}),
    ],
)
def test_mismatched_kinds_are_false(text: str, expected: set[str]) -> None:
    assert selected(text) == expected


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
    ["position == 1", "position != 1", "position < 1", "position >= 1", "position contains 1",
     "position in {1..9999}", "units.nothing == 1", "fields.nothing != 1", "nothing.deep == 1"],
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
        ("malformed", {"response"}),
        ("!malformed", {"command"}),
        ("truncated", set()),
        ("!truncated", {"command", "response"}),
        ("findings", {"response"}),
        ("!findings", {"linked"}),
        ("!reason", set()),
        ("voltage_v", {"response"}),
        ("!servo", {"command"}),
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
        ("cmd in {22}", set()),
        ("servo in {\"3\"}", set()),
        ("!(servo in {0 3})", {"junk", "linked"}),
    ],
)
def test_sets_and_ranges(text: str, expected: set[str]) -> None:
    assert selected(text) == expected


@pytest.mark.parametrize(
    "text, expected",
    [
        ("status_flags contains stall", {"response"}),
        ("status_flags contains overheat", set()),
        ('findings contains "frame.checksum"', {"response"}),
        ("findings contains frame.checksum", {"response"}),
        ("findings contains frame", set()),
        ("response_in contains 7", {"linked"}),
        ("response_in contains 6", set()),
        ("response_in contains \"7\"", set()),
        ("cmd contains monitor", {"command", "response"}),
        ('cmd contains "_"', {"command", "response", "linked"}),
        ("raw contains 4c16", {"command"}),
        ("raw contains 0075", {"command"}),
        ("raw contains ff", {"junk"}),
        ("raw contains FF", set()),
        ("servo contains 3", set()),
        ("name contains \"\\\"left\\\"\"", {"response"}),
    ],
)
def test_contains(text: str, expected: set[str]) -> None:
    assert selected(text) == expected


@pytest.mark.parametrize(
    "text, expected",
    [
        (r'name == "arm \"left\""', {"response"}),
        (r'cmd == "read\\position"', set()),
        ('cmd == "read position"', set()),
        ('cmd == "read_position"', {"linked"}),
        ('cmd == ""', set()),
        ('cmd contains ""', {"command", "response", "linked"}),
        ('cmd == "and"', set()),
    ],
)
def test_strings(text: str, expected: set[str]) -> None:
    assert selected(text) == expected


def test_backslash_escape_is_decoded() -> None:
    assert compile_filter(r'raw == "a\\b"')({"raw": "a\\b"})
    assert compile_filter(r'raw == "a\"b"')({"raw": 'a"b'})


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
    "text",
    [
        "position > 3",
        "fields.position > 3",
        "units.voltage_v > 7",
        "servo == 1 && cmd == read_position && checksum_ok",
        "type == frame && n > 1 && t < 1 && t_end < 1 && dir == command && cmd_id == 1",
        "length > 1 && raw contains 00 && truncated && malformed && documented",
        "reason == noise || channel == 1 || findings contains x",
        "request_in == 1 || response_in contains 1 || latency_s > 0",
        "frame || junk || command || response || finding",
    ],
)
def test_known_names_are_accepted(text: str) -> None:
    compile_filter(text, KNOWN)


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
