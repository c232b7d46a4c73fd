"""The command line as a user meets it: real child processes, real files."""
import csv
import io
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from analyzer.model import Chunk
from analyzer.sources.pcapng import PcapngWriter
from dissectors import build

from conftest import ROOT, one_error_line

PING = build("command", "ping", servo_id=1)
PONG = build("response", "ping", servo_id=1)


@pytest.mark.parametrize("args,expect", [
    (["decode", "no/such/file.bin"], "no/such/file.bin"),
    (["decode", "captures"], "directory"),
    (["decode", "captures/noisy.bin", "--format", "xml"], "invalid choice"),
    (["decode", "captures/noisy.bin", "--bogus"], "unrecognized arguments: --bogus (see 'servoshark decode --help')"),
    (["stats", "--bogus", "captures/noisy.bin"], "unrecognized arguments: --bogus (see 'servoshark stats --help')"),
    (["--bogus", "check", "captures/noisy.bin"], "unrecognized arguments: --bogus (see 'servoshark --help')"),
    (["decode"], "CAPTURE"),
    (["decode", "captures/noisy.bin", "--baud", "fast"], "--baud: not a whole number"),
    (["decode", "captures/noisy.bin", "--timeout", "-3"], "--timeout: must be more than 0"),
    (["decode", "captures/noisy.bin", "--timeout", "0"], "--timeout: must be more than 0"),
    (["decode", "captures/noisy.bin", "--interval-min", "20"], "--interval-min is more than --interval-max"),
    (["decode", "captures/noisy.bin", "--baud", "auto"], "--baud auto needs a live port"),
    (["decode", "captures/noisy.bin", "-Y", "(" * 3000 + "frame" + ")" * 3000], "nests too deeply"),
    (["decode", "captures/noisy.bin", "--rule", "resp.mising=off"], "did you mean 'resp.missing'"),
    (["decode", "captures/noisy.bin", "--rule", "resp.missing=loud"], "level must be off"),
    (["decode", "captures/noisy.bin", "-Y", "servo == && cmd"], "column 10"),
    (["decode", "captures/noisy.bin", "-Y", "postion > 3"], "did you mean 'position'"),
    (["nosuchcommand"], "invalid choice"),
])
def test_bad_input_is_one_line_and_exit_2(cli, args, expect):
    assert expect in one_error_line(cli(*args))


def test_unknown_format_is_an_error(cli, tmp_path):
    path = tmp_path / "notes.doc"
    path.write_text("hello, this is not a capture\n")
    assert "known format" in one_error_line(cli("decode", str(path)))


def test_debug_shows_the_traceback(cli):
    result = cli("--debug", "decode", "no/such/file.bin")
    assert result.returncode != 0
    assert b"Traceback" in result.stderr


def test_empty_capture_is_zero_frames_and_says_so(cli, tmp_path):
    path = tmp_path / "empty.bin"
    path.write_bytes(b"")
    said = f"servoshark: warning: {path}: no bytes read\n".encode()
    for fmt in ("text", "jsonl"):
        result = cli("decode", str(path), "--format", fmt)
        assert result.returncode == 0 and result.stdout == b"" and result.stderr == said
    result = cli("decode", str(path), "--format", "json")
    assert result.returncode == 0 and json.loads(result.stdout) == []


def test_cut_pcapng_decodes_every_whole_block_and_warns(cli, tmp_path):
    path = tmp_path / "cut.pcapng"
    with open(path, "wb") as f:
        w = PcapngWriter(f)
        for i in range(10):
            w.write(Chunk(1_000_000_000 + i * 10_000_000, PING if i % 2 == 0 else PONG))
    data = path.read_bytes()
    path.write_bytes(data[:-7])  # the last block is cut
    result = cli("decode", str(path), "--format", "jsonl")
    assert result.returncode == 0
    records = [json.loads(line) for line in result.stdout.splitlines()]
    frames = [r for r in records if r["type"] == "frame"]
    assert len(frames) == 9 and all(r["checksum_ok"] for r in frames)
    err = result.stderr.decode()
    assert err.startswith("servoshark: warning: ") and "cut off" in err and "Traceback" not in err


def test_stdin(cli):
    result = cli("decode", "-", "--format", "jsonl", input=b"\x00" + PING + PONG)
    assert result.returncode == 0, result.stderr
    records = [json.loads(line) for line in result.stdout.splitlines() if b'"finding"' not in line]
    assert [(r["type"], r.get("cmd")) for r in records] == [("junk", None), ("frame", "ping"), ("frame", "ping")]
    assert records[2]["request_in"] == records[1]["n"] and records[1]["response_in"] == [records[2]["n"]]


def test_filter_selects_frames(cli):
    result = cli("decode", "captures/noisy.bin", "--format", "jsonl", "-Y", "!checksum_ok || junk")
    records = [json.loads(line) for line in result.stdout.splitlines()]
    shown = [r for r in records if r["type"] != "finding"]
    assert shown and all(r["type"] == "junk" or r["checksum_ok"] is not True for r in shown)
    result = cli("decode", "captures/polling.pcapng", "-Y", "servo == 1 && cmd == read_position && response")
    lines = result.stdout.decode().splitlines()
    assert lines and all("rsp    1  read_position" in line for line in lines)


def test_json_and_csv_formats(cli):
    jsonl = [json.loads(x) for x in cli("decode", "captures/logic2.csv", "--format", "jsonl").stdout.splitlines()]
    array = json.loads(cli("decode", "captures/logic2.csv", "--format", "json").stdout)
    assert array == jsonl
    rows = cli("decode", "captures/logic2.csv", "--format", "csv").stdout.decode().splitlines()
    assert rows[0].startswith("n,type,t,t_end,channel,dir,cmd_id,cmd,servo")
    assert len(rows) == len([r for r in jsonl if r["type"] != "finding"]) + 1


@pytest.mark.parametrize("capture", ["captures/misbehaving.pcapng", "captures/compliant.pcapng", "captures/noisy.bin"])
def test_csv_reads_back_as_the_json_lines_say(cli, capture):
    records = [json.loads(x) for x in cli("decode", capture, "--format", "jsonl").stdout.splitlines()]
    records = [r for r in records if r["type"] != "finding"]
    text = cli("decode", capture, "--format", "csv").stdout.decode()
    rows = list(csv.DictReader(io.StringIO(text)))
    assert list(rows[0]) == ["n", "type", "t", "t_end", "channel", "dir", "cmd_id", "cmd", "servo", "length",
                             "checksum_ok", "raw", "request_in", "response_in", "latency_s", "findings", "info"]
    assert len(rows) == len(records)
    answered = 0
    for row, rec in zip(rows, records, strict=True):
        assert int(row["n"]) == rec["n"] and int(row["channel"]) == rec["channel"] and row["raw"] == rec["raw"]
        assert row["checksum_ok"] == {True: "true", False: "false", None: ""}[rec.get("checksum_ok")]
        assert row["response_in"] == " ".join(map(str, rec.get("response_in") or []))
        assert row["findings"] == " ".join(rec["findings"])
        answered += bool(rec.get("response_in"))
    assert answered and any(r["checksum_ok"] == "true" for r in rows)


def test_jsonl_contract_keys(cli):
    records = [json.loads(x) for x in cli("decode", "captures/noisy.bin", "--format", "jsonl").stdout.splitlines()]
    keys = {
        "frame": ["type", "n", "t", "t_lo", "t_hi", "t_end", "t_end_lo", "t_end_hi", "channel", "dir", "cmd_id", "cmd",
                  "servo", "length", "raw", "checksum_ok", "truncated", "malformed", "documented", "fields", "units",
                  "request_in", "response_in", "latency_s", "latency_s_lo", "latency_s_hi", "interval_s",
                  "interval_s_lo", "interval_s_hi", "findings"],
        "junk": ["type", "n", "t", "t_end", "channel", "length", "raw", "reason", "findings"],
        "finding": ["type", "rule", "severity", "frames", "message", "section"],
    }
    assert {r["type"] for r in records} == set(keys)
    for r in records:
        assert list(r) == keys[r["type"]]


def test_help_explains(cli):
    result = cli("decode", "--help")
    out = result.stdout.decode()
    assert result.returncode == 0
    for word in ("-Y", "--format", "jsonl", "pcapng", "saleae", "--baud"):
        assert word in out


@pytest.mark.parametrize("fmt", ["text", "jsonl", "csv"])
def test_output_into_a_closed_pipe_is_quiet(tmp_path, fmt):
    big = tmp_path / "big.bin"
    big.write_bytes((PING + PONG) * 20000)
    proc = subprocess.Popen([sys.executable, "-m", "analyzer", "decode", str(big), "--format", fmt],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read()
    assert proc.wait(timeout=60) == 0 and err == b""


@pytest.mark.parametrize("args", [
    *(["decode", "captures/polling.pcapng", "--format", fmt] for fmt in ("text", "jsonl", "json", "csv")),
    ["decode", "captures/noisy.bin", "-V", "-x"],
    ["check", "captures/polling.pcapng"],
    ["check", "captures/noisy.bin", "--format", "junit"],
    ["stats", "captures/polling.pcapng"],
])
def test_a_full_disk_is_one_error_line(args):
    with open("/dev/full", "w") as full:
        result = subprocess.run([sys.executable, "-m", "analyzer", *args], stdout=full, stderr=subprocess.PIPE,
                                cwd=ROOT, timeout=120)
    assert one_error_line(result) == "servoshark: error: <stdout>: No space left on device"


@pytest.mark.parametrize("env", [{"PYTHONIOENCODING": "ascii"}, {"LC_ALL": "C", "PYTHONUTF8": "0"}],
                         ids=["PYTHONIOENCODING=ascii", "LC_ALL=C"])
def test_an_output_encoding_without_the_degree_sign_gets_deg(env):
    base = {k: v for k, v in os.environ.items() if not k.startswith(("LC_", "LANG", "PYTHONIO", "PYTHONUTF8"))}
    run = lambda *args: subprocess.run([sys.executable, "-m", "analyzer", *args], capture_output=True,  # noqa: E731
                                       cwd=ROOT, timeout=120, env={**base, **env})
    result = run("decode", "captures/polling.pcapng")
    assert result.returncode == 0 and result.stderr == b""
    text = result.stdout.decode("ascii")
    assert "temperature=30.2degC" in text and "position=-61.5deg " in text
    utf8 = subprocess.run([sys.executable, "-m", "analyzer", "decode", "captures/polling.pcapng"],
                          capture_output=True, cwd=ROOT, timeout=120).stdout.decode()
    assert text == utf8.replace("°", "deg")
    csv_out = run("decode", "captures/polling.pcapng", "--format", "csv")
    assert csv_out.returncode == 0 and "30.2degC" in csv_out.stdout.decode("ascii")


def test_debug_after_the_subcommand_means_the_same(cli):
    plain = cli("decode", "captures/noisy.bin")
    after = cli("decode", "captures/noisy.bin", "--debug")
    assert after.returncode == plain.returncode == 0 and after.stdout == plain.stdout and after.stderr == b""
    result = cli("decode", "no/such/file.bin", "--debug")
    assert result.returncode != 0 and b"Traceback" in result.stderr and b"no/such/file.bin" in result.stderr
    assert b"Traceback" in cli("check", "--debug", "no/such/file.bin").stderr


@pytest.mark.skipif(shutil.which("servoshark") is None and not (Path(sys.executable).parent / "servoshark").exists(),
                    reason="the console script is not installed")
def test_console_script():
    exe = shutil.which("servoshark") or str(Path(sys.executable).parent / "servoshark")
    result = subprocess.run([exe, "decode", "captures/document-examples.txt"], capture_output=True, cwd=ROOT,
                            env={**os.environ})
    assert result.returncode == 0
    assert len(result.stdout.splitlines()) == 25


def test_readmes_json_example_is_a_real_line_of_polling(cli):
    readme = (ROOT / "README.md").read_text()
    block = readme.split("```json\n", 1)[1].split("```", 1)[0]
    example = json.loads(block)
    lines = cli("decode", "captures/polling.pcapng", "--format", "jsonl").stdout.decode().splitlines()
    real = next(json.loads(x) for x in lines if json.loads(x).get("n") == example["n"])
    assert list(example) == list(real) and example == real


def test_captures_readme_names_what_the_captures_hold(cli):
    text = (ROOT / "captures" / "README.md").read_text()
    captures = sorted(p.name for p in (ROOT / "captures").iterdir() if p.suffix in (".txt", ".pcapng", ".bin", ".csv"))
    rows = [line.split("|")[1].strip(" `") for line in text.splitlines() if line.startswith("| `")]
    assert sorted(rows) == captures
    for p in (ROOT / "captures" / "expected").iterdir():  # each golden file, by its name or its pattern
        name = p.name
        for capture in captures:
            name = name.replace(capture, "NAME")
        assert f"`{p.name}`" in text or f"`{name}`" in text, p.name
    polling = json.loads(cli("stats", "captures/polling.pcapng", "--format", "json").stdout)
    assert [(c["cmd"], c["commands"], c["responses"]) for c in polling["commands"]] == [
        ("read_position", 15, 15), ("data_monitor", 15, 15)]  # "30 commands, 30 responses"
    assert "25 example packets" in text and len(
        [x for x in (ROOT / "captures" / "document-examples.txt").read_text().splitlines() if x[:1].isdigit()]) == 25


def test_readme_names_every_rule_and_command():
    """The rule ids and the subcommands are a public contract: the README lists them all."""
    from analyzer.cli import SUBCOMMANDS
    from analyzer.rules import RULES

    readme = (ROOT / "README.md").read_text()
    assert [r for r in RULES if f"`{r}`" not in readme] == []
    assert [c for c in SUBCOMMANDS if f"servoshark {c}" not in readme] == []


def test_a_bad_line_keeps_what_came_before(cli, tmp_path):
    """A read error part way: everything before it is decoded and analysed to the end."""
    path = tmp_path / "cut.csv"
    rows = ["name,type,start_time,duration,data"] + [
        f"Async Serial,data,{i * 0.0001:.6f},0.00001,0x{b:02x}" for i, b in enumerate(PING + PONG)]
    path.write_text("\n".join(rows + ["Async Serial,data,0.5,0.00001,zz"]) + "\n")
    result = cli("decode", str(path), "--format", "jsonl")
    assert result.returncode == 2
    records = [json.loads(x) for x in result.stdout.splitlines()]
    frames = [r for r in records if r["type"] == "frame"]
    assert [f["dir"] for f in frames] == ["command", "response"] and frames[0]["response_in"] == [2]
    assert result.stderr.decode().strip().splitlines()[-1].startswith("servoshark: error: ")


def test_filtered_text_keeps_the_capture_clock(cli):
    """As tshark: time from the capture's first record, delta from the record captured before."""
    full = cli("decode", "captures/polling.pcapng").stdout.decode().splitlines()
    shown = cli("decode", "captures/polling.pcapng", "-Y", "servo == 2 && response").stdout.decode().splitlines()
    by_n = {line.split()[0]: line for line in full}
    assert shown and all(line == by_n[line.split()[0]] for line in shown)


def test_readmes_command_examples_are_real_output(cli):
    # Every `$ servoshark ... captures/...` block of the README: its lines (but "...") are lines of the
    # real output.
    readme = (ROOT / "README.md").read_text()
    blocks = [b for b in re.findall(r"```\n\$ (servoshark [^\n]+)\n(.*?)```", readme, re.S) if "captures/" in b[0]]
    assert len(blocks) >= 3
    for command, shown in blocks:
        args = command.split()[1:]
        real = cli(*args).stdout.decode().splitlines()
        for line in shown.splitlines():
            if line.strip() and line.strip() != "...":
                assert line in real, (command, line)
