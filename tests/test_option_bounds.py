"""Every numeric option of every command, fed hostile values: a value in range or one usage error, never a crash.

The options are found by walking the real argparse table, so an option added later is covered
by the same tests, and one whose type is a bare int or float fails them.
"""
import argparse
import math
import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from analyzer.cli import build_parser
from analyzer.commands.argtypes import BAUD_MAX, Number, Whole, baud
from analyzer.errors import UsageError

from conftest import one_error_line

HOSTILE = ["1e308", "-1e308", "inf", "-inf", "nan", "NaN", "infinity", "-0", "0", "1", "-1", "9" * 400,
           "0." + "0" * 400 + "1", "1e-400", "1e99999999999999999999", str(2**31), str(2**63), str(2**64),
           "١", "٣ms", "１", "1_000", " 1", "1 ", "0x10", "", "1e3", "+1", "1.", ".5", "auto", "5ms", "1.5s"]
OTHER_SCRIPTS = ["١", "٣", "१", "１", "௧", "١٠"]  # Arabic-Indic, Devanagari, fullwidth, Tamil: int() reads them all

PARSER = build_parser()


def _commands() -> dict[str, argparse.ArgumentParser]:
    return {name: sub for name, sub in PARSER.commands.choices.items() if name == sub.prog.split()[-1]}


def _needed(sub: argparse.ArgumentParser) -> list[str]:
    """What the command needs besides the option under test: its positionals and required options."""
    argv = []
    for action in sub._actions:
        if not action.option_strings and action.nargs in (None, "+"):
            argv.append("x")
        elif action.option_strings and action.required:
            argv += [action.option_strings[-1], "x"]
    return argv


def _typed() -> list[tuple[str, argparse.Action]]:
    return [(name, action) for name, sub in _commands().items() for action in sub._actions
            if action.type is not None and action.option_strings]


def _numeric() -> list[tuple[str, argparse.Action]]:
    return [(name, action) for name, action in _typed() if isinstance(action.type, Number) or action.type is baud]


TYPED = _typed()
NUMERIC = _numeric()


def _parse(command: str, action: argparse.Action, text: str) -> argparse.Namespace:
    opt = max(action.option_strings, key=len)
    given_as = [f"{opt}={text}"] if opt.startswith("--") else [opt, text]
    return PARSER.parse_args([command, *_needed(_commands()[command]), *given_as])


def _in_range(action: argparse.Action, value: object) -> bool:
    if action.type is baud:
        return value == "auto" or (type(value) is int and 0 < value <= BAUD_MAX)
    number = action.type
    assert isinstance(number, Number)
    if not isinstance(value, int | float) or not math.isfinite(value):
        return False
    if isinstance(number, Whole) and type(value) is not int:
        return False
    return 0 <= value <= number.most * number.scale and (number.zero_ok or value > 0)


def test_the_walk_finds_the_numeric_options_of_every_command():
    found = {(name, max(action.option_strings, key=len)) for name, action in NUMERIC}
    for expected in [("decode", "--timeout"), ("decode", "-c"), ("decode", "--baud"), ("check", "--interval-min"),
                     ("stats", "--gap-chars"), ("view", "--gap-chars"), ("diff", "--time-tolerance"),
                     ("export", "--port"), ("decode", "--latency"), ("record", "--latency"),
                     ("record", "--max-size"), ("record", "--ring"), ("record", "--baud"),
                     ("sim", "--interval"), ("sim", "--sniffers"), ("sim", "--seed"), ("sim", "--duration"),
                     ("demo", "--interval"), ("demo", "--baud")]:
        assert expected in found


@pytest.mark.parametrize(("command", "action"), TYPED, ids=[f"{c}{a.option_strings[-1]}" for c, a in TYPED])
def test_no_option_is_a_bare_int_or_float(command, action):
    # int() and float() read '١', '1_000', 'nan' and 'inf', and have no upper bound.
    assert action.type not in (int, float)


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(option=st.sampled_from(TYPED),
       text=st.sampled_from(HOSTILE) | st.text(max_size=30) | st.integers().map(str)
       | st.floats().map(repr) | st.decimals().map(str))
def test_a_hostile_value_is_in_range_or_one_usage_error(option, text):
    command, action = option
    try:
        parsed = _parse(command, action, text)
    except UsageError as e:
        assert "\n" not in str(e)
        return
    value = getattr(parsed, action.dest)
    if action in [a for _, a in NUMERIC]:
        assert _in_range(action, value[-1] if isinstance(value, list) else value), (text, value)


@pytest.mark.parametrize(("command", "action"), NUMERIC, ids=[f"{c}{a.option_strings[-1]}" for c, a in NUMERIC])
@pytest.mark.parametrize("text", OTHER_SCRIPTS)
def test_only_ascii_digits_are_digits(command, action, text):
    with pytest.raises(UsageError):
        _parse(command, action, text)


@pytest.mark.parametrize(("command", "action"), NUMERIC, ids=[f"{c}{a.option_strings[-1]}" for c, a in NUMERIC])
@pytest.mark.parametrize("text", ["9" * 400, str(2**63)])
def test_a_huge_value_is_refused_with_its_range(command, action, text):
    with pytest.raises(UsageError, match=r"must be (0 to|more than 0 and at most) \d+"):
        _parse(command, action, text)


@pytest.mark.parametrize("argv", [
    ["decode", "captures/polling.pcapng", "--timeout", "1e308"],
    ["check", "captures/polling.pcapng", "--interval-max", "1e308", "--burst-gap", "1e308"],
    ["stats", "captures/polling.pcapng", "--latency-max", "1e308"],
    ["decode", "captures/polling.pcapng", "-c", "100000000000000000000000"],
    ["diff", "captures/polling.pcapng", "captures/polling.pcapng", "--time-tolerance", "9" * 400],
    ["diff", "captures/polling.pcapng", "captures/polling.pcapng", "--time-tolerance", "١ms"],
    ["sim", "--interval", "1e308", "--duration", "1"],
    ["sim", "--fault", "delay=" + "9" * 400],
    ["sim", "--sniffers", "99999999999"],
    ["demo", "--interval", "1e308", "--view", "none", "--duration", "1"],
    ["record", "/dev/null", "-o", "x.pcapng", "--max-size", "1e308"],
    ["export", "captures/polling.pcapng", "--foxglove-ws", "--port", "١"],
], ids=lambda argv: " ".join(a[:12] for a in argv[:1] + argv[-2:]))
def test_the_cli_says_so_in_one_line(cli, argv):
    assert "argument " in one_error_line(cli(*argv))


def test_a_live_port_at_a_baud_no_adapter_has(cli):
    controller, device = os.openpty()
    try:
        line = one_error_line(cli("decode", os.ttyname(device), "--baud", str(2**31), "--duration", "1"))
    finally:
        os.close(controller)
        os.close(device)
    assert f"at most {BAUD_MAX} baud" in line
