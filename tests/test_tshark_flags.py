"""tshark's flags on `decode`: -r, -c, -t, -T fields -e -E, -q, -w, --color, and -Y @FILE."""
import io
import json
import os
import pty
import re
import shutil
import subprocess
import sys
from itertools import pairwise

import pytest

from analyzer.sources import open_capture
from analyzer.sources.hextext import MAX_BAD_LINES
from analyzer.sources.pcapng import PcapngWriter

from conftest import ROOT, one_error_line

POLLING = "captures/polling.pcapng"
NOISY = "captures/noisy.bin"
MISBEHAVING = "captures/misbehaving.pcapng"


def records(cli, *args: str) -> list[dict]:
    result = cli("decode", *args, "--format", "jsonl")
    assert result.returncode == 0, result.stderr
    return [json.loads(x) for x in result.stdout.splitlines() if json.loads(x)["type"] != "finding"]


def lines(result) -> list[str]:
    assert result.returncode == 0, result.stderr
    return result.stdout.decode().splitlines()


# -- -r, -c -----------------------------------------------------------------
def test_r_is_the_capture(cli):
    assert cli("decode", "-r", POLLING).stdout == cli("decode", POLLING).stdout
    assert "two captures" in one_error_line(cli("decode", POLLING, "-r", NOISY))
    assert "CAPTURE (or -r FILE)" in one_error_line(cli("decode"))


def test_c_stops_after_n_records(cli):
    assert [r["n"] for r in records(cli, MISBEHAVING, "-c", "7")] == list(range(1, 8))
    assert len(lines(cli("decode", POLLING, "-c", "3"))) == 3
    # Counted before the filter, as tshark counts packets read.
    assert [r["n"] for r in records(cli, POLLING, "-c", "6", "-Y", "servo == 1")] == [3, 4]
    assert "must be more than 0" in one_error_line(cli("decode", POLLING, "-c", "0"))


# -- -t -----------------------------------------------------------------------
def time_column(line: str) -> str:
    return line.split()[1]


def test_t_formats(cli):
    recs = records(cli, POLLING)
    ts = [round(r["t"] * 1e6) for r in recs]  # us
    epoch = [time_column(ln) for ln in lines(cli("decode", POLLING, "-t", "e"))]
    assert epoch == [f"{t // 10**6}.{t % 10**6:06d}" for t in ts]
    rel = [time_column(ln) for ln in lines(cli("decode", POLLING, "-t", "r"))]
    assert rel == [f"{(t - ts[0]) / 1e6:.6f}" for t in ts]
    delta = [time_column(ln) for ln in lines(cli("decode", POLLING, "-t", "d"))]
    assert delta == [f"{(t - p) / 1e6:.6f}" for p, t in pairwise([ts[0], *ts])]
    # Absolute: the local time of day; here in UTC.
    env = {**os.environ, "TZ": "UTC"}
    out = subprocess.run([sys.executable, "-m", "analyzer", "decode", POLLING, "-t", "a", "-c", "2"], cwd=ROOT,
                         env=env, capture_output=True, check=True).stdout.decode().splitlines()
    day = ts[1] // 10**6 % 86400
    assert time_column(out[1]) == f"{day // 3600:02d}:{day // 60 % 60:02d}:{day % 60:02d}.{ts[1] % 10**6:06d}"
    # One time column, the rest of the line as without -t.
    plain = lines(cli("decode", POLLING))[1].split()
    assert out[1].split()[2:] == plain[3:]


def test_t_on_a_capture_without_times(cli):
    assert all(time_column(ln) == "-" for ln in lines(cli("decode", NOISY, "-t", "e")))


# -- -T fields ------------------------------------------------------------------
def test_fields_are_the_filters_values(cli):
    recs = records(cli, NOISY)
    out = lines(cli("decode", NOISY, "-T", "fields", "-e", "n", "-e", "cmd", "-e", "position_deg",
                    "-e", "checksum_ok", "-e", "junk", "-e", "fields.servo_id", "-E", "separator=;"))
    assert len(out) == len(recs)
    for line, r in zip(out, recs, strict=True):
        n, cmd, pos, ok, junk, servo = line.split(";")
        assert int(n) == r["n"]
        assert cmd == (r.get("cmd") or "")
        units = r.get("units", {})
        assert pos == ("" if "position_deg" not in units else str(units["position_deg"]))
        assert ok == {True: "1", False: "0", None: ""}[r.get("checksum_ok")]
        assert junk == ("1" if r["type"] == "junk" else "0")
        assert servo == str(r.get("fields", {}).get("servo_id", ""))


def test_fields_header_quote_and_lists(cli):
    out = lines(cli("decode", NOISY, "-T", "fields", "-e", "n", "-e", "findings", "-E", "header=y",
                    "-E", "quote=d", "-E", "separator=/t", "-c", "3"))
    assert out[0] == "n\tfindings"
    assert out[3] == '"3"\t"resp.unsolicited,servo.protection"'


def test_fields_bad_names_and_options(cli):
    assert "did you mean 'position_deg'" in one_error_line(cli("decode", NOISY, "-T", "fields", "-e", "position_dg"))
    assert "needs at least one -e" in one_error_line(cli("decode", NOISY, "-T", "fields"))
    assert "need -T fields" in one_error_line(cli("decode", NOISY, "-e", "n"))
    assert "separator=C" in one_error_line(cli("decode", NOISY, "-T", "fields", "-e", "n", "-E", "sep=,"))


# -- -q -----------------------------------------------------------------------
def test_q_prints_only_the_summary(cli):
    assert lines(cli("decode", NOISY, "-q")) == ["captures/noisy.bin: 13 frames, 2 junk runs, 13 findings"]
    assert lines(cli("decode", NOISY, "-q", "-Y", "junk")) == [
        "captures/noisy.bin: 13 frames, 2 junk runs, 13 findings, 2 shown"]


# -- -w -----------------------------------------------------------------------
def test_w_writes_what_the_filter_keeps(cli, tmp_path):
    out = tmp_path / "kept.pcapng"
    result = cli("decode", MISBEHAVING, "-Y", "finding || servo == 1", "-w", str(out))
    assert result.returncode == 0 and result.stdout == b"", result.stderr
    kept = [r for r in records(cli, MISBEHAVING, "-Y", "finding || servo == 1")]
    assert f"wrote {out}: {len(kept)} records".encode() in result.stderr
    # One packet per record: the same bytes, at the record's last byte.
    chunks = list(open_capture(str(out)).chunks)
    assert [c.data.hex() for c in chunks] == [r["raw"] for r in kept]
    assert all(abs(c.t_ns - r["t_end"] * 1e9) < 1000 for r, c in zip(kept, chunks, strict=True))


def test_w_reads_back_with_the_same_analysis(cli, tmp_path):
    """The whole capture written and read again decodes to the same records (times to the ns)."""
    out = tmp_path / "all.pcapng"
    assert cli("decode", POLLING, "-w", str(out)).returncode == 0
    assert cli("decode", str(out), "--format", "jsonl").stdout == cli("decode", POLLING, "--format", "jsonl").stdout
    assert cli("diff", NOISY, str(cli_write(cli, NOISY, tmp_path))).returncode == 0


def cli_write(cli, capture, tmp_path):
    out = tmp_path / "w.pcapng"
    assert cli("decode", capture, "-w", str(out)).returncode == 0
    return out


@pytest.mark.skipif(shutil.which("tshark") is None, reason="tshark is not installed")
def test_w_file_as_tshark_reads_it(cli, tmp_path):
    out = tmp_path / "m.pcapng"
    assert cli("decode", MISBEHAVING, "-w", str(out)).returncode == 0
    result = subprocess.run(["tshark", "-r", str(out), "-T", "fields", "-e", "frame.number", "-e", "frame.comment",
                             "-e", "frame.packet_flags_direction"], capture_output=True, timeout=120)
    assert result.returncode == 0, result.stderr
    rows = [ln.split("\t") for ln in result.stdout.decode().splitlines()]
    result = cli("decode", MISBEHAVING, "--format", "jsonl")
    lines_ = [json.loads(x) for x in result.stdout.splitlines()]
    recs = [r for r in lines_ if r["type"] != "finding"]
    assert [int(r[0]) for r in rows] == [r["n"] for r in recs]
    by_n: dict[int, list[str]] = {}
    current = None
    for r in lines_:
        if r["type"] == "finding":
            by_n.setdefault(current, []).append(f"{r['severity']} {r['rule']}: {r['message']}")
        else:
            current = r["n"]
    for row, r in zip(rows, recs, strict=True):
        assert row[1] == ",".join(by_n.get(r["n"], []))  # tshark joins a packet's comments with commas
        direction = {"command": "0x00000002", "response": "0x00000001"}.get(r.get("dir"), "")
        assert row[2] == direction


def test_w_to_standard_output(cli):
    result = cli("decode", NOISY, "-w", "-", "-q")
    assert result.stdout[:4] == b"\x0a\x0d\x0d\x0a"
    assert result.stderr.decode().startswith("captures/noisy.bin: 13 frames")
    assert cli("decode", "-", "--format", "jsonl", input=result.stdout).stdout == \
        cli("decode", NOISY, "--format", "jsonl").stdout


def test_w_unwritable_is_one_error_line(cli, tmp_path):
    assert "cannot write" in one_error_line(cli("decode", NOISY, "-w", str(tmp_path / "no" / "such.pcapng")))
    assert "/dev/full: cannot write: No space left on device" in one_error_line(cli("decode", NOISY, "-w", "/dev/full"))


def test_P_prints_beside_w(cli, tmp_path):
    result = cli("decode", NOISY, "-w", str(tmp_path / "x.pcapng"), "-P")
    assert result.stdout == cli("decode", NOISY).stdout


# -- --color --------------------------------------------------------------------
ESC = b"\x1b["
WITHOUT_NO_COLOR = {k: v for k, v in os.environ.items() if k != "NO_COLOR"}


def on_a_terminal(*args: str, env: dict | None = None) -> bytes:
    """decode's output when its standard output is a terminal (a real pty)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "analyzer", "decode", *args], cwd=ROOT, stdout=slave,
                            stderr=subprocess.PIPE, env={**WITHOUT_NO_COLOR, **(env or {})})
    os.close(slave)
    out = b""
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # EIO: the child closed its end
            break
        if not data:
            break
        out += data
    proc.wait(timeout=60)
    os.close(master)
    return out


def test_color(cli):
    assert ESC not in cli("decode", NOISY).stdout  # auto, into a pipe
    assert ESC not in cli("decode", NOISY, "--color", "never").stdout
    colored = cli("decode", NOISY, "--color", "always").stdout.decode()
    assert "\x1b[31m" in colored  # errors red
    red = [ln for ln in colored.splitlines() if ln.startswith("\x1b[31m")]
    assert any("bad checksum" in ln for ln in red) and any(" junk " in ln for ln in red)
    assert all(ln.endswith("\x1b[0m") for ln in colored.splitlines() if ln.startswith("\x1b["))
    assert any(not ln.startswith("\x1b[") for ln in colored.splitlines())  # an unknown command has no family
    # auto: colour on a terminal, none when NO_COLOR is set; --color always overrides NO_COLOR.
    assert ESC in on_a_terminal(NOISY)
    assert ESC not in on_a_terminal(NOISY, env={"NO_COLOR": "1"})
    assert ESC in on_a_terminal(NOISY, "--color", "always", env={"NO_COLOR": "1"})


def test_color_by_family(cli):
    out = cli("decode", "captures/compliant.pcapng", "--color", "always").stdout.decode().splitlines()
    codes = {re.search(r" (?:cmd|rsp) +(?:\d+|all)? +(\w+)", ln)[1]: ln[2:4] for ln in out if ln.startswith("\x1b[")}
    assert codes["ping"] == codes["read_data"] != codes["single_turn_time"]  # basic, position
    assert codes["sync"] == codes["async_write"] != codes["ping"]


# -- -Y @FILE -------------------------------------------------------------------
def test_filter_from_a_file(cli, tmp_path):
    f = tmp_path / "servo1.filter"
    f.write_text("# servo 1's reads\nservo == 1\n  && dir == command  # commands only\n")
    assert cli("decode", POLLING, "-Y", f"@{f}").stdout == cli("decode", POLLING, "-Y",
                                                               "servo == 1 && dir == command").stdout
    assert "cannot read the filter" in one_error_line(cli("decode", POLLING, "-Y", f"@{tmp_path / 'none'}"))
    f.write_text("servo ==")
    assert "bad filter" in one_error_line(cli("decode", POLLING, "-Y", f"@{f}"))


def test_w_never_destroys_a_file(cli, tmp_path):
    own = tmp_path / "self.pcapng"
    shutil.copy(ROOT / POLLING, own)
    before = own.read_bytes()
    assert "is the capture being read" in one_error_line(cli("decode", str(own), "-w", str(own)))
    other_name = tmp_path / "link.pcapng"
    os.link(own, other_name)  # the same file by another name
    assert "is the capture being read" in one_error_line(cli("decode", str(own), "-w", str(other_name)))
    assert own.read_bytes() == before
    # A capture that cannot be opened leaves the -w file as it was.
    kept = tmp_path / "w.pcapng"
    kept.write_bytes(before)
    assert "no such file" in one_error_line(cli("decode", str(tmp_path / "nope.bin"), "-w", str(kept)))
    assert kept.read_bytes() == before


def test_w_a_time_pcapng_cannot_hold(cli, tmp_path):
    # A hex text line stamped before 1970: an EPB has no room for it, so it is written without a time.
    (tmp_path / "n.txt").write_text("-0.5 12 4c 01 01 00 60\n1.0 12 4c 01 01 00 60\n")
    result = cli("decode", str(tmp_path / "n.txt"), "-w", "-")
    assert result.returncode == 0, result.stderr
    assert result.stderr.decode().count("a time pcapng cannot hold") == 1
    path = tmp_path / "n.pcapng"
    path.write_bytes(result.stdout)
    assert [c.t_ns for c in open_capture(str(path)).chunks] == [None, 1_000_000_000 + 5 * 86_806]


def test_a_filter_file_is_bounded(cli):
    assert "-Y /dev/zero: more than 1 MB" in one_error_line(cli("decode", POLLING, "-Y", "@/dev/zero"))


def test_fields_quote_escapes_quotes_as_csv_does(cli):
    import csv
    columns = ("decode", "captures/document-examples.txt", "-T", "fields", "-e", "n", "-e", "records")
    plain = lines(cli(*columns))
    quoted = lines(cli(*columns, "-E", "quote=d"))
    assert any('"' in ln.split("\t")[1] for ln in plain)  # a value with quotes in it: sync records as JSON
    assert list(csv.reader(quoted, delimiter="\t")) == [ln.split("\t") for ln in plain]


def test_fields_times_have_nine_decimals_as_tshark(cli):
    out = lines(cli("decode", POLLING, "-T", "fields", "-e", "t", "-e", "t_end"))
    jsonl = records(cli, POLLING)
    for line, rec in zip(out, jsonl, strict=True):
        t, t_end = line.split("\t")
        assert re.fullmatch(r"\d+\.\d{9}", t) and re.fullmatch(r"\d+\.\d{9}", t_end), line
        assert abs(float(t) - rec["t"]) < 1e-6 and abs(float(t_end) - rec["t_end"]) < 1e-6
    assert lines(cli("decode", NOISY, "-T", "fields", "-e", "t", "-c", "1")) == [""]  # no time: empty


def test_t_a_and_e_on_relative_times(cli):
    # A Saleae export's times are since the capture started: no clock time, no epoch.
    for fmt in ("a", "e"):
        assert all(time_column(ln) == "-" for ln in lines(cli("decode", "captures/logic2.csv", "-t", fmt)))
    assert time_column(lines(cli("decode", "captures/logic2.csv", "-t", "r"))[1]) != "-"


def test_warnings_count_in_words(cli, tmp_path):
    chunks = list(open_capture(str(ROOT / POLLING)).chunks)
    head = io.BytesIO()
    w = PcapngWriter(head, ["ttyUSB0"])
    w.write(chunks[0])
    w.write(chunks[1])
    (tmp_path / "cut.pcapng").write_bytes(head.getvalue()[:-10])  # the second packet cut short
    err = cli("decode", str(tmp_path / "cut.pcapng")).stderr.decode()
    assert "decoded the 1 packet before it" in err, err
    (tmp_path / "bad.txt").write_text("0.0 12 4c 01 01 00 60\n" + "zz\n" * (MAX_BAD_LINES + 1))
    err = cli("decode", str(tmp_path / "bad.txt")).stderr.decode()
    assert "... and 1 more bad line\n" in err, err
