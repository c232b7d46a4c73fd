"""The security pass: the display-filter language reaches no Python; the files servoshark
opens are those its command line names, never ones a capture's content names; and nothing
goes on the network but the Foxglove server, on loopback, when asked for.

The filter attempts run in a child process with a generous timeout (a hang fails, it does
not stall the run), under an audit hook: compiling and testing a filter raises no audited
event at all (no import, compile, exec, open, os or subprocess call). The capture runs
record every audited event that names a marker planted in the captures, and compare the
directory tree before and after. The network runs are traced with strace.
"""
from __future__ import annotations

import ast
import ipaddress
import json
import os
import re
import shutil
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from analyzer.filters import MAX_NESTING
from analyzer.sources import open_capture

from conftest import ROOT, one_error_line, servoshark
from test_sim import read_banner

STRACE = shutil.which("strace")
needs_strace = pytest.mark.skipif(STRACE is None, reason="strace is not installed: the network test traces syscalls")
TIMEOUT = 300  # for a child that should take seconds: a hang fails, it does not stall the run

# ---------------------------------------------------------------------------------------------
# 1. The filter language cannot reach Python.

# Records the attempts are tested on: a ping command and its response from servo 3, and junk.
RECORDS = [
    {"type": "frame", "n": 1, "t": 0.0, "t_end": 0.0005, "dir": "command", "cmd_id": 1, "cmd": "ping",
     "servo": 3, "length": 1, "raw": "124c01010363", "checksum_ok": True, "truncated": False, "malformed": None,
     "documented": True, "fields": {"servo_id": 3}, "units": {}, "findings": [], "response_in": [2]},
    {"type": "frame", "n": 2, "t": 0.001, "t_end": 0.0015, "dir": "response", "cmd_id": 1, "cmd": "ping",
     "servo": 3, "length": 1, "raw": "051c01010326", "checksum_ok": True, "truncated": False, "malformed": None,
     "documented": True, "fields": {"servo_id": 3}, "units": {}, "findings": [], "request_in": 1,
     "latency_s": 0.001},
    {"type": "junk", "n": 3, "t": 0.002, "t_end": 0.002, "raw": "2e2e2f", "length": 3, "reason": "noise",
     "findings": []},
]
MB = 1_000_000
TOO_DEEP = f"the filter nests too deeply (more than {MAX_NESTING} parentheses)"

# name: (filter, what the CLI's compile gives: an error message's part, or the records selected)
ATTEMPTS: dict[str, tuple[str, str | list[int]]] = {
    "import and call": ("__import__('os').system('touch pwned')", "unexpected character '''"),
    "import name": ('__import__("os")', "unknown field '__import__'"),
    "builtins": ("__builtins__", "unknown field '__builtins__'"),
    "dunder compared": ("__class__ == 1", "unknown field '__class__'"),
    "attribute": ("x.__class__", "unknown field 'x.__class__'"),
    "attribute of a record key": ("servo.__class__.__mro__", "unknown field 'servo.__class__.__mro__'"),
    "attribute of a container": ("fields.__dict__", "unknown field 'fields.__dict__'"),
    "attribute of units": ("units.__class__ == 1", "unknown field 'units.__class__'"),
    "subscript": ("servo[0]", "unexpected character '['"),
    "call": ("servo()", "expected '&&', '||' or end of filter, found '('"),
    "format string alone": ('"{0.__class__}"', "expected a test, found '\"{0.__class__}\"'"),
    "format string as a name": ('cmd == "{0.__class__.__init__.__globals__}"', "unknown command name '{0."),
    "format string as a text": ('malformed == "{0.__class__}"', []),
    "percent format": ('cmd == "%s%n%x"', "unknown command name '%s%n%x'"),
    "f-string": ('f"{__import__(1)}"', "unknown field 'f'"),
    "lambda": ("lambda: 1", "unexpected character ':'"),
    "lambda in parentheses": ("(lambda r: True)", "unexpected character ':'"),
    "walrus": ("(x := 1)", "unexpected character ':'"),
    "eval": ("eval('1')", "unexpected character '''"),
    "a statement after": ("servo == 3; import os", "unexpected character ';'"),
    "a line after": ("servo == 3\nimport os", "expected '&&', '||' or end of filter, found 'import'"),
    "backslash": ("servo == 3 \\", "unexpected character '\\'"),
    "NUL": ("servo\x00 == 3", "unexpected character '\\x00'"),
    "NUL in a string": ('malformed contains "\x00"', []),
    "terminal escape": ("servo == 3 \x1b[2J", "unexpected character '\\x1b'"),
    "bidi override": ("servo\u202e == 3", "unexpected character '\\u202e'"),
    "zero-width space": ("ser\u200bvo == 3", "unexpected character '\\u200b'"),
    "lone surrogate": ("servo == \udcff", "unexpected character '\\udcff'"),
    "Cyrillic o": ("serv\u043e == 3", "unknown field 'serv\u043e'; did you mean 'servo'?"),
    "fullwidth letters": ("\uff53\uff45\uff52\uff56\uff4f == 3", "unknown field '\uff53\uff45\uff52\uff56\uff4f'"),
    "fullwidth equals": ("servo \uff1d\uff1d 3", "unexpected character '\uff1d'"),
    "Arabic-Indic digit": ("servo == \u0663", "servo is a number; \u0663 is not"),
    "digits of two scripts": ("servo == 1\u0663", "servo is a number; 1\u0663 is not"),
    "ideographic spaces": ("servo\u3000==\u30003", [0, 1]),
    "nested to the limit": ("(" * MAX_NESTING + "junk" + ")" * MAX_NESTING, [2]),
    "nested 10k deep": ("(" * 10_000 + "frame" + ")" * 10_000, TOO_DEEP),
    "nested 100k deep": ("(" * 100_000 + "frame" + ")" * 100_000, TOO_DEEP),
    "100k parentheses never closed": ("(" * 100_000, TOO_DEEP),
    "100k nots in parentheses": ("(!" * 100_000 + "junk", TOO_DEEP),
    "100k-term or": ("||".join(["n==9"] * 99_999 + ["n==2"]), [1]),
    "1 MB string": ('malformed contains "' + "a" * (MB - 30) + '"', []),
    "1 MB of bytes": ("raw contains " + "ab" * (MB // 2 - 10), []),
    "1 MB of spaces": (" " * (MB - 10) + "junk", [2]),
    "1 MB name": ("a" * (MB - 10), f"unknown field '{'a' * 21}...'"),  # a message quotes 24 at most
    "1 MB command name": ("cmd == " + "p" * (MB - 10), f"unknown command name '{'p' * 21}...'"),
    "1 MB integer": ("servo == " + "9" * (MB - 10), "is out of range (at most about 1.8e308)"),
    "1 MB hex integer": ("servo == 0x" + "f" * (MB - 12), "is out of range (at most about 1.8e308)"),
    "1 MB fraction": ("latency_s < 0." + "0" * (MB - 20) + "1", []),
}

# Compiles and tests every attempt, with the CLI's known fields and (all but the big ones) with
# none (the view's servo shortcut), under an audit hook that is on only while a filter compiles or runs.
ATTEMPT_DRIVER = r"""
import json, sys
from analyzer.filters import FilterError, compile_filter
from dissectors import field_names

attempts, records = json.load(open(sys.argv[1]))
known = field_names()
# Each path of the compiler once before watching: what Python does on a first use is not the filter's.
for warm in ("servo == 1 && cmd == ping || !(latency_s in {1..2, 3}) || raw contains x", "cmd == pingg",
             "nosuch", "servo == 1e999", "(" * 101, "servo == x", "@"):
    for k in (known, None):
        try:
            compile_filter(warm, k)(records[0])
        except FilterError as e:
            str(e)
watching, events = False, []

def hook(event, args):
    if watching:
        events.append(f"{event} {args!r}"[:300])

sys.addaudithook(hook)
out = {}
for name, text in attempts.items():
    got = []
    for k in (known, None) if len(text) < 10_000 else (known,):  # the big ones once: they take seconds
        watching = True
        try:
            predicate = compile_filter(text, k)
            results = [predicate(r) for r in records]
            got.append({"ok": [i for i, v in enumerate(results) if v is True],
                        "bools": all(type(v) is bool for v in results)})
        except FilterError as e:
            got.append({"error": e.message, "shown": str(e)})
        except BaseException as e:
            got.append({"crash": f"{type(e).__name__}: {e}"[:300]})
        finally:
            watching = False
    out[name] = {"known": got[0], "unknown": got[1:], "events": events[:]}
    events.clear()
json.dump(out, sys.stdout)
"""


@pytest.fixture(scope="module")
def attempted(tmp_path_factory) -> dict:
    cases = tmp_path_factory.mktemp("filters") / "attempts.json"
    cases.write_text(json.dumps([{k: v[0] for k, v in ATTEMPTS.items()}, RECORDS]))  # a lone surrogate too
    run = subprocess.run([sys.executable, "-c", ATTEMPT_DRIVER, str(cases)], cwd=ROOT, capture_output=True,
                         timeout=TIMEOUT)
    assert run.returncode == 0, run.stderr.decode()
    return json.loads(run.stdout)


@pytest.mark.parametrize("name", ATTEMPTS)
def test_a_filter_attempt_is_a_one_line_error_or_a_plain_test(attempted, name):
    expected = ATTEMPTS[name][1]
    got = attempted[name]
    assert got["events"] == [], "compiling or running the filter did something Python audits"
    for outcome in (got["known"], *got["unknown"]):
        assert "crash" not in outcome
        if "error" in outcome:
            shown = outcome["shown"]
            assert shown.isprintable() and len(shown) < 200, shown  # one line, control characters escaped
        else:
            assert outcome["bools"]
    if isinstance(expected, str):
        assert expected in got["known"].get("error", ""), got["known"]
        assert "<class" not in got["known"]["shown"]  # a brace in a filter is never formatted
    else:
        assert got["known"].get("ok") == expected, got["known"]


@pytest.fixture
def work(tmp_path) -> Path:
    """An empty working directory, for a run that must leave it empty."""
    (tmp_path / "work").mkdir()
    return tmp_path / "work"


def tree(top: Path) -> dict[str, tuple]:
    """Every path under `top` with its kind, size, mtime and content: what a run may not change."""
    out = {}
    for path in sorted(top.rglob("*")):
        st = path.lstat()
        if path.is_dir() and not path.is_symlink():
            out[str(path.relative_to(top))] = (st.st_mode, None, None, None)  # its mtime moves with its files
        else:
            data = path.read_bytes() if path.is_file() and not path.is_symlink() else None
            out[str(path.relative_to(top))] = (st.st_mode, st.st_size, st.st_mtime_ns, data)
    return out


# Through the real command line, as a user types them; the big ones from a file (-Y @FILE),
# since one argument is at most 128 KiB on Linux and none can hold a NUL.
CLI_ATTEMPTS = ["import and call", "format string as a name", "terminal escape", "nested 10k deep"]
FILE_ATTEMPTS = ["NUL", "nested 100k deep", "1 MB string"]


@pytest.mark.parametrize("name", CLI_ATTEMPTS + FILE_ATTEMPTS)
def test_a_filter_attempt_through_the_command_line(tmp_path, work, name):
    text, expected = ATTEMPTS[name]
    if name in FILE_ATTEMPTS:
        (tmp_path / "attempt.filter").write_text(text, encoding="utf-8")
        arg = f"@{tmp_path / 'attempt.filter'}"
    else:
        arg = text
    capture = tmp_path / "capture.txt"
    capture.write_text("12 4c 01 01 03 63\n05 1c 01 01 03 26\n2e 2e 2f\n")  # ping servo 3, its answer, junk
    before = tree(tmp_path)
    result = servoshark("decode", "-Y", arg, str(capture), "-T", "jsonl", cwd=work)
    if isinstance(expected, str):
        line = one_error_line(result)
        assert expected in line and line.startswith("servoshark: error: bad filter at column ")
        assert line.isprintable() and "<class" not in line
        assert result.stdout == b""
    else:
        assert result.returncode == 0, result.stderr.decode()
        assert [json.loads(r)["n"] - 1 for r in result.stdout.splitlines()] == expected
    assert tree(tmp_path) == before  # `touch pwned` never ran


# ---------------------------------------------------------------------------------------------
# 2. The files are those the command line names, never ones a capture's content names.

MARK = "zzcanary"  # in every path-like string the captures hold, and in no name the command line gives
PING, PONG = bytes.fromhex("124c01010363"), bytes.fromhex("051c01010326")  # servo 3, checksums right


def planted(root: Path) -> list[str]:
    """Path-like strings for the captures: relative, absolute, home, URLs, options, shell, format."""
    return ["../../zzcanary-up", "../../zzcanary-up.pcapng", f"{root}/abs/zzcanary-abs",
            f"{root}/abs/zzcanary-exists", "zzcanary-here", "./zzcanary-here.pcapng", "~/zzcanary-home",
            "@zzcanary-at", "-zzcanary-dash", f"file://{root}/abs/zzcanary-url", "socket://127.0.0.1:9/zzcanary",
            "..\\..\\zzcanary-win", "$(touch zzcanary-sh)", "`touch zzcanary-tick`", "zzcanary-%s%n{0}",
            "zzcanary-\x1b]0;title\x07\x1b[2J"]  # and a terminal's escapes: none may reach the output


def _option(code: int, value: bytes) -> bytes:
    return struct.pack("<HH", code, len(value)) + value + b"\0" * (-len(value) % 4)


def _block(btype: int, body: bytes) -> bytes:
    body += b"\0" * (-len(body) % 4)
    return struct.pack("<II", btype, len(body) + 12) + body + struct.pack("<I", len(body) + 12)


def hostile_pcapng(strings: list[str]) -> bytes:
    """A two-interface pcapng whose every text is a path: section, interface and packet options,
    a name resolution block, a custom block, decryption secrets; and a packet of path bytes."""
    texts = [s.encode() for s in strings]

    def options(*codes: int) -> bytes:
        return b"".join(_option(c, t) for c in codes for t in texts) + _option(0, b"")

    comment, shb_hardware, shb_os, shb_userappl, if_name, if_description, if_tsresol = 1, 2, 3, 4, 2, 3, 9
    out = _block(0x0A0D0D0A, struct.pack("<IHHq", 0x1A2B3C4D, 1, 0, -1)
                 + options(comment, shb_hardware, shb_os, shb_userappl))
    for name in texts[1:3]:
        out += _block(1, struct.pack("<HHI", 147, 0, 0) + _option(if_name, name) + _option(if_description, name)
                      + _option(if_tsresol, b"\x09") + options(comment))
    names = b"\x7f\0\0\x01" + b"".join(t + b"\0" for t in texts)
    out += _block(4, struct.pack("<HH", 1, len(names)) + names + b"\0" * (-len(names) % 4)
                  + struct.pack("<HH", 0, 0) + options(comment))
    out += _block(0x0A, struct.pack("<II", 0x544C534B, len(texts[0])) + texts[0])  # TLS key log secrets
    out += _block(0xBAD, struct.pack("<I", 32473) + b"\n".join(texts))  # a custom block, experimental PEN
    t = 1_700_000_000_000_000_000
    for i, (iface, data) in enumerate([(0, PING), (1, PONG), (0, PING), (1, PONG), (0, "\n".join(strings).encode())]):
        ts = t + i * 1_000_000
        out += _block(6, struct.pack("<IIIII", iface, ts >> 32, ts & 0xFFFFFFFF, len(data), len(data))
                      + data + b"\0" * (-len(data) % 4) + options(comment))
    out += _block(5, struct.pack("<III", 0, (t + 9_000_000) >> 32, (t + 9_000_000) & 0xFFFFFFFF) + options(comment))
    return out


def hostile_mcap(strings: list[str], path: Path) -> None:
    """An MCAP as servoshark writes one, with paths for its profile, library, metadata, schema and
    channel names, extra topics, and attachments named as paths."""
    import base64

    from mcap.writer import Writer

    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile=strings[0], library=strings[1])
        w.add_metadata("servoshark", {"source": strings[2], "format": strings[3], "timing": "exact",
                                      "baud": "115200", "log_time": strings[4], "servoshark_version": strings[5]})
        w.add_metadata(strings[6], {s: s for s in strings})
        schema = w.register_schema(strings[7], "jsonschema", json.dumps({"title": strings[8]}).encode())
        raw = w.register_channel("/bus/raw", "json", schema, metadata={s: s for s in strings})
        other = w.register_channel(strings[9], "json", schema, metadata={s: s for s in strings})
        t = 1_700_000_000_000_000_000
        for i, data in enumerate([PING, PONG, PING, PONG, "\n".join(strings).encode()]):
            ts = t + i * 1_000_000
            message = {"t_ns": ts, "data": base64.b64encode(data).decode(), "channel": 0, "start": i == 0}
            w.add_message(raw, ts, json.dumps(message).encode(), ts)
            w.add_message(other, ts, json.dumps({"path": strings[i]}).encode(), ts)
        for s in strings:
            w.add_attachment(t, t, s, s, s.encode())
        w.finish()


def hostile_saleae(strings: list[str]) -> str:
    """A Logic 2 export with path-like extra columns and analyzer names (two of them: a tap)."""
    def quoted(s: str) -> str:
        return '"' + s.replace('"', '""') + '"'

    lines = [",".join(["name", "type", "start_time", "duration", "data", *map(quoted, strings)])]
    t = 0.001
    for name, frame in ((strings[0], PING), (strings[1], PONG), (strings[0], PING), (strings[1], PONG)):
        for b in frame:
            lines.append(",".join([quoted(name), "data", f"{t:.9f}", "0.000082465", f"0x{b:02X}",
                                   *map(quoted, strings)]))
            t += 0.0000868
        t += 0.001
    return "\n".join(lines) + "\n"


def hostile_hex(strings: list[str]) -> str:
    return "".join(f"# {s}\n" for s in strings) + f"0.000 {PING.hex(' ')}  # {strings[0]}\n0.001 {PONG.hex(' ')}\n"


# Runs the commands one after another in one process, as `python -m analyzer` runs one, with
# every audited event that names the marker kept: an open, a stat, a mkdir, a rename, a spawn...
PATHS_DRIVER = r"""
import io, json, os, sys
from analyzer.cli import main

commands, marks = json.loads(sys.argv[1]), json.loads(sys.argv[2])
seen = {mark: [] for mark in marks}

def hook(event, args):
    text = repr(args)
    for mark in marks:
        if mark in text:
            seen[mark].append(f"{event} {text}"[:300])

sys.addaudithook(hook)
import socket
socket.socket(socket.AF_UNIX).close()  # a control for the trace: it sees this one
results = []
for argv in commands:
    out = io.BytesIO()
    sys.stdout = held = io.TextIOWrapper(out, encoding="utf-8")  # held: main() wraps its buffer anew
    sys.stderr = io.StringIO()
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    sys.stdout.flush()
    printed = out.getvalue().decode("utf-8", "replace") + sys.stderr.getvalue()
    results.append([argv, code, sys.stderr.getvalue(), sorted({c for c in printed if c < " " and c not in "\t\n"})])
sys.stdout, sys.stderr = open(os.devnull, "w"), sys.__stderr__
if os.environ.get("VIEW_CAPTURE"):
    # The view, headless: every tab, then w and Enter, which writes its default file in the cwd.
    import asyncio
    from analyzer.sources import open_capture
    from analyzer.tui.app import ViewApp

    async def view():
        app = ViewApp(open_capture(os.environ["VIEW_CAPTURE"]), clock=False)
        async with app.run_test(size=(150, 45)) as pilot:
            while not app.index.done:
                await pilot.pause(0.05)
            for key in ("2", "3", "4", "1", "w"):
                await pilot.press(key)
                await pilot.pause()
            await pilot.press("enter")
            await app.workers.wait_for_complete()
            await pilot.pause()
            await pilot.press("q")

    asyncio.run(view())
sys.__stdout__.write(json.dumps({"results": results, "seen": seen}))
"""

FORMATS = {"pcapng": "hostile-pcapng.pcapng", "mcap": "hostile-mcap.mcap", "saleae": "hostile-saleae.csv",
           "hex": "hostile-hex.txt"}


def strace(log: Path) -> list[str]:
    """The prefix that traces a command's socket calls (and its children's) into `log`."""
    return [STRACE, "-f", "-q", "--seccomp-bpf", "-e", "trace=socket,connect,bind,sendto", "-e", "signal=none",
            "-o", str(log)]


class HostileRun:
    """Every capture command over captures full of path-like strings, in one traced child."""

    def __init__(self, base: Path):
        self.root = root = base / "root"
        self.work = work = root / "a" / "b" / "work"  # ../../ from here is inside root
        for d in (work, root / "abs", root / "home", root / "tmp", root / "in", root / "out"):
            d.mkdir(parents=True)
        for existing in (root / "zzcanary-up", root / "abs" / "zzcanary-exists", work / "zzcanary-here"):
            existing.write_text("a file a capture names: never to be read\n")
        strings = planted(root)
        self.inputs = {fmt: root / "in" / name for fmt, name in FORMATS.items()}
        self.inputs["pcapng"].write_bytes(hostile_pcapng(strings))
        hostile_mcap(strings, self.inputs["mcap"])
        self.inputs["saleae"].write_text(hostile_saleae(strings))
        self.inputs["hex"].write_text(hostile_hex(strings))
        out = root / "out"
        self.commands: list[list[str]] = []
        self.outputs = {work / "hostile-pcapng-all.pcapng"}  # the view's default: the capture's name, and -all
        for fmt, path in self.inputs.items():
            p = str(path)
            made = [out / f"{fmt}-w.pcapng", out / f"{fmt}.pcapng", out / f"{fmt}.mcap"]
            self.outputs.update(made)
            self.commands += [
                ["decode", p, "-V", "-x"], ["decode", p, "-T", "jsonl"], ["decode", p, "-T", "json"],
                ["decode", p, "-T", "fields", "-e", "n", "-e", "cmd", "-e", "raw", "-e", "findings"],
                ["decode", p, "-w", str(made[0])], ["check", p], ["check", p, "--format", "junit"],
                ["stats", p, "--format", "json"], ["export", p, "--pcapng", str(made[1]), "--mcap", str(made[2])],
                ["diff", p, p, "--format", "json"],
                # what the exports carry on (interface names, the source) read again
                ["decode", str(made[1]), "-V"], ["decode", str(made[2]), "-V"], ["check", str(made[2])],
            ]
        # and the commands that read no capture, for the network trace
        self.commands += [["completion", "bash"], ["completion", "zsh"], ["wireshark", "print"]]
        self.before = tree(root)
        self.log = base / "strace.log" if STRACE else None
        env = {**os.environ, "HOME": str(root / "home"), "TMPDIR": str(root / "tmp"),
               "XDG_CONFIG_HOME": str(root / "home" / ".config"), "VIEW_CAPTURE": str(self.inputs["pcapng"]),
               "PYTHONPATH": str(ROOT)}
        prefix = strace(self.log) if STRACE else []
        marks = [MARK, FORMATS["pcapng"]]  # and a name the command line does give, to see the hook see it
        argv = [*prefix, sys.executable, "-c", PATHS_DRIVER, json.dumps(self.commands), json.dumps(marks)]
        run = subprocess.run(argv, cwd=work, env=env, capture_output=True, timeout=TIMEOUT)
        assert run.returncode == 0, run.stderr.decode()[-3000:]
        got = json.loads(run.stdout)
        self.results, self.seen = got["results"], got["seen"]
        self.after = tree(root)


@pytest.fixture(scope="module")
def hostile(tmp_path_factory) -> HostileRun:
    return HostileRun(tmp_path_factory.mktemp("hostile"))


def test_every_command_reads_the_hostile_captures(hostile):
    for argv, code, err, controls in hostile.results:
        assert code in (0, 1), (argv, code, err)  # 1: check found something
        assert "Traceback" not in err and "internal error" not in err, (argv, err)
        assert controls == [], (argv, controls)  # the capture's escapes are not the terminal's
    # They are captures servoshark reads, not files it refuses: the frames are in them, and the
    # interface names are carried on into the export.
    for fmt, path in hostile.inputs.items():
        data, _ = read(path)
        assert PING in data and PONG in data, fmt
    names = tuple(planted(hostile.root)[1:3])
    assert read(hostile.inputs["pcapng"])[1] == read(hostile.root / "out" / "pcapng.pcapng")[1] == names


def read(path: Path) -> tuple[bytes, tuple[str, ...] | None]:
    """A capture's bytes, and its interfaces' names."""
    with open_capture(str(path)) as capture:
        return b"".join(c.data for c in capture.chunks), capture.interfaces


def test_no_path_a_capture_holds_is_opened_or_named_to_the_system(hostile):
    assert hostile.seen[MARK] == []
    # The hook does see what the command line names.
    assert any(e.startswith("open ") for e in hostile.seen[FORMATS["pcapng"]])


def test_only_the_files_the_command_line_names_are_made(hostile):
    before, after = hostile.before, hostile.after
    made = {hostile.root / p for p in after.keys() - before.keys()}
    assert made == hostile.outputs
    assert all(after[p] == before[p] for p in before), [p for p in before if after.get(p) != before[p]]
    assert all(hostile.after[str(p.relative_to(hostile.root))][1] > 0 for p in made)  # and they were written
    assert not [p for p in after if MARK in p and p not in before]


# ---------------------------------------------------------------------------------------------
# 3. No network, but the Foxglove server on loopback when asked for.

INET = re.compile(r"\b[AP]F_INET6?\b")
LOOPBACK = re.compile(r'inet_addr\("127\.0\.0\.1"\)|inet_pton\(AF_INET6, "::1"')


def inet_calls(log: Path) -> list[str]:
    """The traced calls that make or use an IPv4 or IPv6 socket."""
    return [line for line in log.read_text().splitlines() if INET.search(line)]


def traced(proc: subprocess.Popen, traced_by_strace: bool) -> int:
    """The pid of the program itself: strace's child when strace runs it."""
    if not traced_by_strace:
        return proc.pid
    children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")
    end = time.monotonic() + 60
    while time.monotonic() < end:
        for kid in children.read_text().split():  # strace forks probes of the kernel's features too
            try:
                if Path(f"/proc/{kid}/cmdline").read_bytes().split(b"\0")[0] == os.fsencode(sys.executable):
                    return int(kid)  # it has exec'd: before, it is a copy of strace
            except OSError:
                pass
        time.sleep(0.05)
    raise AssertionError("strace started no servoshark")


def listening(pid: int) -> set[tuple[str, int]]:
    """The (address, port) of each TCP socket of `pid` that listens, from /proc."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            found = re.fullmatch(r"socket:\[(\d+)\]", os.readlink(f"/proc/{pid}/fd/{fd}"))
        except OSError:
            continue
        if found:
            inodes.add(found.group(1))
    out = set()
    for table in ("tcp", "tcp6"):
        path = Path(f"/proc/{pid}/net/{table}")
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            fields = line.split()
            local, state, inode = fields[1], fields[3], fields[9]
            if state == "0A" and inode in inodes:  # TCP_LISTEN
                address, port = local.split(":")
                raw = bytes.fromhex(address)
                if sys.byteorder == "little":  # /proc prints each 32-bit word in host order
                    raw = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
                out.add((ipaddress.ip_address(raw).compressed, int(port, 16)))
    return out


@needs_strace
def test_the_capture_commands_open_no_network_socket(hostile):
    text = hostile.log.read_text()
    assert re.search(r"socket\(AF_UNIX", text), "the trace saw not even the control socket"
    assert inet_calls(hostile.log) == []


def start_sim(tmp: Path, prefix: list[str]) -> subprocess.Popen:
    proc = subprocess.Popen([*prefix, sys.executable, "-m", "analyzer", "sim", "--link-master", str(tmp / "master"),
                             "--link-sniffer", str(tmp / "sniffer"), "--master", "polling", "--seed", "2",
                             "--duration", "120"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    read_banner(proc, timeout=60)
    return proc


def end(proc: subprocess.Popen, pid: int, sig: int = signal.SIGTERM) -> bytes:
    """Signal the program (not strace, which holds fatal signals while it runs one) and wait."""
    try:
        os.kill(pid, sig)
    except ProcessLookupError:
        pass  # it has ended
    return proc.communicate(timeout=60)[1]


@needs_strace
def test_sim_and_a_record_of_its_sniffer_open_no_network_socket(tmp_path):
    sim_log, record_log, out = tmp_path / "sim.strace", tmp_path / "record.strace", tmp_path / "bus.pcapng"
    sim = start_sim(tmp_path, strace(sim_log))
    try:
        record = subprocess.run([*strace(record_log), sys.executable, "-m", "analyzer", "record",
                                 str(tmp_path / "sniffer"), "-o", str(out), "--duration", "1.5"],
                                cwd=ROOT, capture_output=True, timeout=TIMEOUT)
    finally:
        err = end(sim, traced(sim, True))
    assert sim.returncode == 0, err.decode()
    assert record.returncode == 0, record.stderr.decode()
    assert read(out)[0]  # the master polled, the sniffer saw it
    for log in (sim_log, record_log):
        assert "+++ exited with 0 +++" in log.read_text()  # it was traced to its end
        assert inet_calls(log) == [], log.name


def test_the_foxglove_server_listens_on_loopback_only(tmp_path):
    pytest.importorskip("foxglove", reason="the foxglove extra is not installed: pip install -e '.[foxglove]'")
    log = tmp_path / "export.strace"
    sim = start_sim(tmp_path, [])
    try:
        # --port 0: any free port, so that no other run's server is in the way; the address is the default.
        export = subprocess.Popen([*(strace(log) if STRACE else []), sys.executable, "-m", "analyzer", "export",
                                   str(tmp_path / "sniffer"), "--foxglove-ws", "--port", "0", "--duration", "120"],
                                  cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        pid = traced(export, STRACE is not None)
        try:
            line = export.stderr.readline().decode()
            served = re.search(r"on ws://127\.0\.0\.1:(\d+)$", line.strip())
            assert served, line
            sockets = listening(pid)
        finally:
            err = end(export, pid, signal.SIGINT)
    finally:
        end(sim, sim.pid)
    assert export.returncode == 0, err.decode()
    assert (("127.0.0.1", int(served.group(1))) in sockets)
    assert all(address in ("127.0.0.1", "::1") for address, _ in sockets), sockets
    if STRACE:
        calls = inet_calls(log)
        binds = [c for c in calls if re.search(r"\bbind\(", c)]
        assert binds and all(LOOPBACK.search(c) for c in binds), binds
        connects = [c for c in calls if re.search(r"\bconnect\(", c)]
        assert all(LOOPBACK.search(c) for c in connects), connects


NETWORK_MODULES = {"socket", "socketserver", "ssl", "asyncore", "urllib", "urllib3", "http", "requests", "httpx",
                   "aiohttp", "websocket", "websockets", "ftplib", "smtplib", "poplib", "imaplib", "nntplib",
                   "telnetlib", "xmlrpc", "paramiko", "zmq", "foxglove"}


def imported(path: Path) -> set[str]:
    """The top-level modules a file imports, statically or through importlib with a constant name."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
        elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)
              and ast.unparse(node.func) in ("__import__", "importlib.import_module", "import_module")):
            names.add(node.args[0].value)
    return {name.split(".")[0] for name in names}


def test_only_the_foxglove_export_imports_a_network_library():
    found = {}
    for path in sorted([*ROOT.glob("analyzer/**/*.py"), *ROOT.glob("dissectors/**/*.py")]):
        network = imported(path) & NETWORK_MODULES
        if network:
            found[str(path.relative_to(ROOT))] = network
    # pyserial's socket:// and rfc2217:// ports are network ports too, opened only when the command line names one.
    assert found == {"analyzer/commands/export.py": {"foxglove"}}
