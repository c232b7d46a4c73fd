"""`servoshark check` as CI runs it: real child processes, reports checked against `decode --format jsonl`."""
import json
import os
import pty
import shutil
import socket
import subprocess
import sys
import threading
import time
from collections import Counter

import pytest

from analyzer.options import SEVERITIES
from analyzer.rules import RULES
from analyzer.sources.pcapng import PcapngWriter
from analyzer.synth import polling
from dissectors import build

from conftest import ROOT, junit_xml, one_error_line

NOISY = "captures/noisy.bin"
# The error rules that fire on noisy.bin; with all of them off, only warnings and info remain.
NOISY_ERRORS = ("frame.checksum", "frame.truncated", "resp.unsolicited", "frame.length")
TIMING_RULES = [r for r in RULES if r.startswith("timing.")]


def decoded_records(cli, capture: str, *extra: str) -> list[dict]:
    result = cli("decode", capture, "--format", "jsonl", *extra)
    assert result.returncode == 0, result.stderr
    return [json.loads(line) for line in result.stdout.decode().splitlines()]


def check_json(cli, capture: str, *extra: str) -> tuple[int, dict]:
    result = cli("check", capture, "--format", "json", *extra)
    assert result.returncode in (0, 1), result.stderr
    return result.returncode, json.loads(result.stdout)


def at_or_above(severity: str, level: str) -> bool:
    return SEVERITIES.index(severity) >= SEVERITIES.index(level)


def rules_off(*ids: str) -> list[str]:
    return [arg for rid in ids for arg in ("--rule", f"{rid}=off")]


# -- exit codes -----------------------------------------------------------
def test_noisy_fails_on_its_checksum_errors(cli):
    result = cli("check", NOISY)
    assert result.returncode == 1, result.stderr
    assert result.stderr == b""
    out = result.stdout.decode()
    lines = out.splitlines()
    assert lines[0] == "captures/noisy.bin: 13 frames, 4 junk bytes, timing none (no times)"
    assert "error    frame.checksum              x1  section 3.1  frames 4  checksum mismatch" in lines
    assert "         checksum 0x6a, the bytes sum to 0xaa" in lines
    assert lines[-1] == "4 errors, 6 warnings, 3 info; fail-on error: FAIL"


def test_blocks_are_most_severe_first_then_in_catalog_order(cli):
    out = cli("check", NOISY).stdout.decode().splitlines()
    blocks = [line.split() for line in out if line.split() and line.split()[0] in SEVERITIES]
    order = list(RULES)
    keys = [(-SEVERITIES.index(sev), order.index(rid)) for sev, rid, *_ in blocks]
    assert keys == sorted(keys)
    assert [b[2] for b in blocks if b[1] == "resp.missing"] == ["x3"]
    assert "frames 2, 5, 7" in next(line for line in out if " resp.missing " in line)


@pytest.mark.parametrize("capture,level,code", [
    (NOISY, "error", 1), (NOISY, "warning", 1), (NOISY, "info", 1),
    # Each example command follows the last 5 ms later, before its answer was due: collisions.
    ("captures/document-examples.txt", "error", 1),
    ("captures/compliant.pcapng", "warning", 0),  # info only
    ("captures/compliant.pcapng", "info", 1),
    ("captures/logic2.csv", "warning", 0),  # one info finding
    ("captures/logic2.csv", "info", 1),
    ("captures/polling.pcapng", "info", 0),  # a healthy bus
])
def test_fail_on_level(cli, capture, level, code):
    result = cli("check", capture, "--fail-on", level)
    assert result.returncode == code, result.stdout
    assert result.stdout.decode().splitlines()[-1].endswith(f"fail-on {level}: {'FAIL' if code else 'PASS'}")


def test_switching_off_every_error_rule_passes(cli):
    result = cli("check", NOISY, *rules_off(*NOISY_ERRORS, "param.servo_id"))
    assert result.returncode == 0, result.stdout
    out = result.stdout.decode()
    assert out.splitlines()[-1] == "0 errors, 6 warnings, 3 info; fail-on error: PASS"
    assert "frame.checksum" not in out


@pytest.mark.parametrize("left_on", NOISY_ERRORS)
def test_each_error_rule_alone_fails(cli, left_on):
    others = [r for r in NOISY_ERRORS if r != left_on]
    assert cli("check", NOISY, *rules_off(*others)).returncode == 1


def test_raising_a_warning_to_an_error_fails(cli):
    warnings_only = rules_off(*NOISY_ERRORS, "param.servo_id")
    assert cli("check", NOISY, *warnings_only).returncode == 0
    result = cli("check", NOISY, *warnings_only, "--rule", "resp.missing=error")
    assert result.returncode == 1
    lines = result.stdout.decode().splitlines()
    assert any(line.startswith("error    resp.missing") for line in lines)
    assert lines[-1] == "3 errors, 3 warnings, 3 info; fail-on error: FAIL"


def test_lowering_an_error_passes(cli):
    args = rules_off("frame.checksum", "frame.truncated", "resp.unsolicited")
    assert cli("check", NOISY, *args).returncode == 1
    assert cli("check", NOISY, *args, "--rule", "frame.length=warning").returncode == 0


def test_stdin_is_a_capture(cli):
    result = cli("check", "-", input=(ROOT / NOISY).read_bytes())
    assert result.returncode == 1
    assert result.stdout.decode().startswith("-: 13 frames")


# -- timing quality -------------------------------------------------------
@pytest.mark.parametrize("capture,timing", [
    (NOISY, "none"), ("captures/polling.pcapng", "exact"), ("captures/logic2.csv", "exact"),
])
def test_report_says_how_good_the_times_are(cli, capture, timing):
    _, doc = check_json(cli, capture)
    assert doc["timing"] == timing
    assert doc["not_run"] == (TIMING_RULES if timing == "none" else [])
    assert (doc["duration_s"] is None) == (timing == "none")
    text = cli("check", capture).stdout.decode().splitlines()
    assert f"timing {timing}" in text[0]
    assert any(line.startswith("not run, the capture has no times:") for line in text) == (timing == "none")


def test_timing_rules_switched_off_are_not_listed_as_not_run(cli):
    _, doc = check_json(cli, NOISY, *rules_off("timing.intra_frame_gap"))
    assert doc["not_run"] == [r for r in TIMING_RULES if r != "timing.intra_frame_gap"]


# -- JSON -----------------------------------------------------------------
@pytest.mark.parametrize("capture", [NOISY, "captures/document-examples.txt", "captures/logic2.csv"])
def test_json_findings_are_decodes_findings(cli, capture):
    code, doc = check_json(cli, capture)
    records = decoded_records(cli, capture)
    numbers = {r["n"] for r in records if r["type"] != "finding"}
    expected = [{k: v for k, v in r.items() if k != "type"} for r in records if r["type"] == "finding"]
    assert doc["findings"] == expected
    assert all(set(f["frames"]) <= numbers and f["frames"] for f in doc["findings"])
    assert set(doc) == {"capture", "timing", "timing_bounds", "frames", "junk_bytes", "duration_s", "findings",
                        "counts", "rules", "not_run", "undecided", "result", "fail_on", "min_severity", "left_out"}
    assert doc["capture"] == capture
    assert doc["frames"] == sum(r["type"] == "frame" for r in records)
    assert doc["junk_bytes"] == sum(r["length"] for r in records if r["type"] == "junk")
    by_severity = Counter(f["severity"] for f in expected)
    assert doc["counts"] == {s: by_severity[s] for s in ("error", "warning", "info")}
    by_rule = Counter(f["rule"] for f in expected)
    assert doc["rules"] == {rid: by_rule[rid] for rid in RULES}
    assert doc["fail_on"] == "error"
    assert doc["result"] == ("fail" if by_severity["error"] else "pass")
    assert code == (1 if by_severity["error"] else 0)


def test_json_reflects_rule_levels(cli):
    _, doc = check_json(cli, NOISY, "--rule", "bus.junk=error", *rules_off("resp.missing"), "--fail-on", "info")
    assert "resp.missing" not in doc["rules"] and len(doc["rules"]) == len(RULES) - 1
    assert {f["severity"] for f in doc["findings"] if f["rule"] == "bus.junk"} == {"error"}
    assert doc["counts"] == {"error": 5, "warning": 2, "info": 3}
    assert doc["fail_on"] == "info"


# -- JUnit ----------------------------------------------------------------
@pytest.mark.parametrize("off", [(), ("bus.junk", "resp.missing", "timing.command_interval")])
@pytest.mark.parametrize("level", SEVERITIES)
def test_junit_has_one_testcase_per_active_rule_and_one_failure_per_failed_rule(cli, off, level):
    result = cli("check", NOISY, "--format", "junit", "--fail-on", level, *rules_off(*off))
    assert result.returncode == 1
    root = junit_xml(result.stdout)
    assert root.tag == "testsuites"
    (suite,) = root.findall("testsuite")
    assert suite.get("name") == "servoshark check"
    cases = suite.findall("testcase")
    active = [rid for rid in RULES if rid not in off]
    assert [c.get("name") for c in cases] == active
    assert all(c.get("classname") == "servoshark." + c.get("name").split(".")[0] for c in cases)
    assert suite.get("tests") == root.get("tests") == str(len(RULES) - len(off))

    # The same capture's JSON report: each rule with findings at or above fail-on is one failed testcase
    # that lists them all, in capture order.
    _, doc = check_json(cli, NOISY, "--fail-on", level, *rules_off(*off))
    due: dict[str, list[dict]] = {}
    for f in doc["findings"]:
        if at_or_above(f["severity"], level):
            due.setdefault(f["rule"], []).append(f)
    assert due
    for case in cases:
        fails = case.findall("failure")
        assert len(fails) == (1 if case.get("name") in due else 0)
        if fails:
            found = due[case.get("name")]
            (x,) = fails
            assert x.get("type") == max((f["severity"] for f in found), key=SEVERITIES.index)
            assert x.get("message").startswith(found[0]["message"])
            assert ("more finding" in x.get("message")) == (len(found) > 1)
            listed = x.text.splitlines()[1:]
            assert [line.split(": ", 2)[2] for line in listed] == [f["message"] for f in found]
    assert suite.get("failures") == root.get("failures") == str(len(due))
    below = [f for f in doc["findings"] if not at_or_above(f["severity"], level)]
    for f in below:
        case = next(c for c in cases if c.get("name") == f["rule"])
        assert f["message"] in case.findtext("system-out")
    skipped = [c.get("name") for c in cases if c.find("skipped") is not None]
    assert skipped == [r for r in TIMING_RULES if r not in off]


def test_junit_of_a_clean_capture_has_no_failures(cli):
    result = cli("check", "captures/polling.pcapng", "--format", "junit")
    assert result.returncode == 0
    suite = junit_xml(result.stdout).find("testsuite")
    assert len(suite.findall("testcase")) == len(RULES)
    assert suite.get("failures") == "0" and suite.get("skipped") == "0"
    assert not suite.findall(".//failure") and not suite.findall(".//skipped")


# -- bad input ------------------------------------------------------------
@pytest.mark.parametrize("args,expect", [
    (["check", "no/such/file.bin"], "no/such/file.bin"),
    (["check", NOISY, "--fail-on", "fatal"], "invalid choice: 'fatal'"),
    (["check", NOISY, "--format", "xml"], "invalid choice: 'xml'"),
    (["check", NOISY, "--rule", "frame.cheksum=off"], "did you mean 'frame.checksum'"),
    (["check", NOISY, "--rule", "frame.checksum"], "expected ID=LEVEL"),
    (["check", NOISY, "--rule", "frame.checksum=loud"], "level must be off"),
    (["check"], "CAPTURE"),
])
def test_bad_input_is_one_line_and_exit_2(cli, args, expect):
    result = cli(*args)
    assert result.stdout == b""
    assert expect in one_error_line(result)


# -- progress -------------------------------------------------------------
@pytest.fixture(scope="module")
def long_capture(tmp_path_factory):
    """60,000 frames of a healthy bus: a second or so of work."""
    path = tmp_path_factory.mktemp("long") / "long.pcapng"
    with open(path, "wb") as f:
        w = PcapngWriter(f)
        for chunk in polling((0, 1, 2), cycles=10_000):
            w.write(chunk)
    return path


def _stderr_on_a_terminal(*args: str) -> tuple[int, bytes, bytes]:
    leader, follower = pty.openpty()
    with subprocess.Popen([sys.executable, "-m", "analyzer", *args], stdout=subprocess.PIPE, stderr=follower,
                          cwd=ROOT) as child:
        os.close(follower)
        out = child.stdout.read()
        err = b""
        while True:
            try:
                data = os.read(leader, 4096)
            except OSError:  # the terminal closed with the child
                break
            if not data:
                break
            err += data
        code = child.wait(timeout=120)
    os.close(leader)
    return code, out, err


def test_progress_on_a_terminal_is_shown_then_cleared(long_capture):
    code, out, err = _stderr_on_a_terminal("check", str(long_capture))
    assert code == 0
    assert b"\rchecked " in err and b"k frames" in err
    assert err.endswith(b"\r\x1b[K")
    assert out.decode().startswith(f"{long_capture}: 60000 frames")


def test_no_progress_when_stderr_is_not_a_terminal(cli, long_capture):
    result = cli("check", str(long_capture))
    assert result.returncode == 0 and result.stderr == b""


# -- a live port ----------------------------------------------------------
@pytest.mark.parametrize("command", ["check", "stats", "decode"])
def test_a_server_that_closes_ends_the_capture_like_an_end_of_file(command):
    """A socket:// port that sends one ping and closes: what it sent is the whole capture, exit 0."""
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]

    def serve():
        conn, _ = server.accept()
        time.sleep(0.3)
        conn.sendall(build("command", "ping", servo_id=1))
        time.sleep(0.3)
        conn.close()

    threading.Thread(target=serve, daemon=True).start()
    try:
        result = subprocess.run([sys.executable, "-m", "analyzer", command, f"socket://127.0.0.1:{port}",
                                 "--duration", "10"], capture_output=True, cwd=ROOT, timeout=60)
    finally:
        server.close()
    assert result.returncode == 0, result.stderr
    err = result.stderr.decode().splitlines()
    if command == "decode":  # the frames on stdout, their count on stderr
        assert "ping" in result.stdout.decode()
        summary = err.pop(0)
        assert summary.startswith(f"servoshark: socket://127.0.0.1:{port}: 1 frame, 0 junk runs, ")
        assert ", 6 bytes" in summary
    else:
        assert result.stdout.decode().startswith(f"socket://127.0.0.1:{port}: 1 frame, 0 junk bytes")
    assert err == [f"servoshark: socket://127.0.0.1:{port}: the server closed the connection"]


def test_counts_of_one_are_said_in_the_singular(cli, tmp_path):
    bad = bytearray(build("command", "ping", servo_id=1))
    bad[-1] ^= 0xFF
    path = tmp_path / "one.bin"
    path.write_bytes(b"\x00" + bytes(bad))
    # the byte before the frame is the capture's edge: made a warning, it is the one warning
    report = cli("check", str(path), "--rule", "capture.edge=warning").stdout.decode()
    assert f"{path}: 1 frame, 1 junk byte, timing none" in report
    assert report.endswith("1 error, 1 warning, 0 info; fail-on error: FAIL\n")
    stats = cli("stats", str(path)).stdout.decode()
    assert stats.startswith(f"{path}: 1 frame, 1 junk byte, 7 bytes, timing none")
    assert "1 frames" not in report + stats and "1 bytes" not in report + stats


@pytest.mark.parametrize("name, escaped", [
    ("bell\x07and\x1b[31mescape.pcapng", "bell\\x07and\\x1b[31mescape.pcapng"),
    (os.fsdecode(b"latin1-\xe9.pcapng"), "latin1-\\udce9.pcapng"),  # a byte that is no UTF-8
    ("not-a-char-\ufffe.pcapng", "not-a-char-\\ufffe.pcapng"),
])
@pytest.mark.parametrize("command", ["check", "diff"])
def test_junit_of_a_path_xml_cannot_hold_is_still_xml(cli, tmp_path, name, escaped, command):
    path = tmp_path / name
    shutil.copy(ROOT / "captures" / "polling.pcapng", path)
    args = [str(path)] if command == "check" else [str(path), "captures/misbehaving.pcapng"]
    result = cli(command, *args, "--format", "junit")
    assert result.returncode in (0, 1) and b"Traceback" not in result.stderr, result.stderr
    # the path is there, with what XML cannot hold written as its escape
    assert str(tmp_path / escaped) in {p.get("value") for p in junit_xml(result.stdout).iter("property")}
