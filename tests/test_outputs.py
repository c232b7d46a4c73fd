"""Nothing is overwritten: every output of every command is checked against the capture being read
(standard input's too) and against the other outputs, as files, before any is opened; `-` is standard
output for every output option; a reader that goes away early ends the command quietly."""
import os
import shutil
import subprocess
import sys

import pytest

from conftest import ROOT, one_error_line
from livebus import pty
from test_sim import servoshark_sim

POLLING = ROOT / "captures" / "polling.pcapng"
MCAP_MAGIC = b"\x89MCAP0\r\n"


def run(*args: str, stdin=None, stdout=subprocess.PIPE, cwd=ROOT) -> subprocess.CompletedProcess:
    """The real command line with standard input and output as given (an open file, a pipe's end)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}  # this tree's package from any directory
    return subprocess.run([sys.executable, "-m", "analyzer", *args], stdin=stdin, stdout=stdout,
                          stderr=subprocess.PIPE, cwd=cwd, env=env, timeout=120)


@pytest.fixture
def capture(tmp_path):
    path = tmp_path / "in.pcapng"
    shutil.copy(POLLING, path)
    return path


# -- 1: the capture being read, by any name or none ------------------------------------------------
@pytest.mark.parametrize("args", [
    ("decode", "-", "-w", "IN"),
    ("export", "-", "--mcap", "IN"),
    ("export", "-", "--pcapng", "IN"),
    ("export", "-", "--mcap", "OTHER", "--pcapng", "IN"),
], ids=["decode-w", "export-mcap", "export-pcapng", "second-output"])
def test_an_output_is_never_the_capture_on_standard_input(capture, tmp_path, args):
    before = capture.read_bytes()
    argv = [str(capture) if a == "IN" else str(tmp_path / "other") if a == "OTHER" else a for a in args]
    with open(capture, "rb") as stdin:
        assert "is the capture being read" in one_error_line(run(*argv, stdin=stdin))
    assert capture.read_bytes() == before
    assert not (tmp_path / "other").exists()  # refused before any output was opened


@pytest.mark.parametrize("args", [
    ("decode", "IN"), ("decode", "IN", "-w", "-"), ("check", "IN"), ("stats", "IN"), ("export", "IN", "--mcap", "-"),
], ids=["decode", "decode-w", "check", "stats", "export"])
def test_standard_output_is_never_the_capture(capture, args):
    before = capture.read_bytes()
    with open(capture, "ab") as stdout:  # `>> IN`: the shell does not cut it, the command would add to it
        assert "standard output is the capture being read" in one_error_line(
            run(*(str(capture) if a == "IN" else a for a in args), stdout=stdout))
    assert capture.read_bytes() == before


def test_an_output_through_a_symlink_to_the_capture_is_refused(capture, tmp_path):
    (tmp_path / "link.pcapng").symlink_to(capture)
    before = capture.read_bytes()
    for args in (("decode", str(capture), "-w"), ("export", str(capture), "--pcapng")):
        assert "is the capture being read" in one_error_line(run(*args, str(tmp_path / "link.pcapng")))
    assert capture.read_bytes() == before


@pytest.mark.parametrize("command,option", [("record", "-o"), ("record", "--mcap"), ("decode", "-w"),
                                            ("export", "--pcapng")])
def test_an_output_is_never_the_port_being_read(tmp_path, command, option):
    with pty() as port:
        (tmp_path / "port").symlink_to(port.path)  # by another name, as /dev/serial/by-id/... is
        extra = ("-o", str(tmp_path / "r.pcapng")) if option == "--mcap" else ()
        result = run(command, port.path, *extra, option, str(tmp_path / "port"), "--duration", "1")
        assert "is the capture being read" in one_error_line(result)
        assert port.pending() == b""  # nothing was written towards the bus


# -- 2: two outputs that are one file -------------------------------------------------------------
@pytest.mark.parametrize("how", ["same-path", "symlink", "hard-link", "dot-dot"])
def test_two_outputs_of_one_file_are_one_error_line(tmp_path, how):
    out = tmp_path / "out"
    out.write_bytes(b"kept")
    other = {"same-path": out, "symlink": tmp_path / "sym", "hard-link": tmp_path / "hard",
             "dot-dot": tmp_path / "sub" / ".." / "out"}[how]
    if how == "symlink":
        other.symlink_to(out)
    elif how == "hard-link":
        os.link(out, other)
    elif how == "dot-dot":
        (tmp_path / "sub").mkdir()
    line = one_error_line(run("export", str(POLLING), "--mcap", str(out), "--pcapng", str(other)))
    assert line == (f"servoshark: error: --pcapng {other} is the MCAP being written (--mcap {out}): "
                    "give each output a file of its own")
    assert out.read_bytes() == b"kept"


def test_two_outputs_of_one_file_not_there_yet_are_refused(tmp_path):
    line = one_error_line(run("export", str(POLLING), "--mcap", str(tmp_path / "new"),
                              "--pcapng", str(tmp_path / "." / "new")))
    assert "is the MCAP being written" in line and not (tmp_path / "new").exists()


def test_outputs_that_hold_nothing_may_be_one(tmp_path):
    result = run("export", str(POLLING), "--mcap", os.devnull, "--pcapng", os.devnull)
    assert (result.returncode, result.stderr) == (0, b"")


def test_an_output_that_is_standard_output_and_a_file_at_once_is_refused(tmp_path):
    out = tmp_path / "out"
    with open(out, "ab") as stdout:
        line = one_error_line(run("export", str(POLLING), "--mcap", "-", "--pcapng", str(out), stdout=stdout))
    assert f"--pcapng {out} is the MCAP being written (--mcap -)" in line
    assert out.read_bytes() == b""


def test_record_outputs_of_one_file_are_refused(tmp_path):
    pcapng = tmp_path / "r.pcapng"
    pcapng.write_bytes(b"kept")
    os.link(pcapng, tmp_path / "r.mcap")
    with pty() as port:
        line = one_error_line(run("record", port.path, "-o", str(pcapng), "--mcap", str(tmp_path / "r.mcap")))
    assert "--mcap" in line and "is the pcapng being written (-o" in line
    assert pcapng.read_bytes() == b"kept"


@pytest.mark.parametrize("args,says", [
    (("--link-master", "L", "--link-sniffer", "L"), "--link-sniffer L is the symlink being written (--link-master L)"),
    (("--link-master", "L", "--wire-log", "L"), "--wire-log L is the symlink being written (--link-master L)"),
    (("--link-master", "-"), "--link-master -: a symlink is made there; give a path"),
    (("--wire-log", "-"), "--wire-log -: standard output lists the ptys; give a path"),
], ids=["two-links", "link-and-log", "link-stdout", "log-stdout"])
def test_sim_outputs_are_checked_as_files(tmp_path, args, says):
    line = one_error_line(run("sim", *args, "--duration", "5", cwd=tmp_path))
    assert line.startswith(f"servoshark: error: {says}")
    assert os.listdir(tmp_path) == []  # no symlink, no log, no file named "-"


# -- 5: a reader that goes away --------------------------------------------------------------------
def closed_pipe() -> int:
    """The writing end of a pipe whose reader is gone (`| head -c 10` after its 10 bytes)."""
    read, write = os.pipe()
    os.close(read)
    return write


@pytest.mark.parametrize("args", [
    ("decode", "LONG"), ("decode", "LONG", "-w", "-"), ("export", "LONG", "--mcap", "-"),
    ("export", "LONG", "--pcapng", "-"), ("export", "LONG", "--pcapng", "-", "--mcap", "OUT"),
], ids=["text", "decode-w", "export-mcap", "export-pcapng", "pcapng-beside-a-file"])
def test_binary_into_a_closed_pipe_ends_quietly_as_text_does(long_capture, tmp_path, args):
    out = closed_pipe()
    try:
        result = run(*(str(long_capture) if a == "LONG" else str(tmp_path / "o.mcap") if a == "OUT" else a
                       for a in args), stdout=out)
    finally:
        os.close(out)
    assert (result.returncode, result.stderr) == (0, b"")
    if "OUT" in args:  # the file beside the pipe is still finished: its footer and closing magic
        data = (tmp_path / "o.mcap").read_bytes()
        assert data.startswith(MCAP_MAGIC) and data.endswith(MCAP_MAGIC)


# -- 6: "-" is standard output for every output option ---------------------------------------------
def test_record_mcap_dash_is_standard_output(tmp_path):
    with servoshark_sim(tmp_path, "--servos", "0", "--master", "polling", "--seed", "3") as sim:
        result = run("record", sim.sniffer, "-o", "r.pcapng", "--mcap", "-", "--duration", "1.5", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith(MCAP_MAGIC) and not (tmp_path / "-").exists()
    (tmp_path / "r.mcap").write_bytes(result.stdout)
    frames = [run("decode", str(tmp_path / name), "--format", "jsonl").stdout for name in ("r.pcapng", "r.mcap")]
    assert frames[0].count(b'"frame"') > 5 and frames[0] == frames[1]


def test_record_dash_twice_is_one_error_line(tmp_path):
    with pty() as port:
        line = one_error_line(run("record", port.path, "-o", "-", "--mcap", "-", cwd=tmp_path))
    assert line == "servoshark: error: -o - and --mcap -: only one can go to standard output"


def test_wireshark_install_dir_dash_is_not_a_folder(tmp_path):
    line = one_error_line(run("wireshark", "install", "--dir", "-", cwd=tmp_path))
    assert "--dir -" in line and "wireshark print" in line and not (tmp_path / "-").exists()


# -- 7: wireshark install --dir FILE ---------------------------------------------------------------
@pytest.mark.parametrize("under", ["", "sub"])
def test_wireshark_install_into_a_file_says_not_a_directory(tmp_path, under):
    file = tmp_path / "plugins"
    file.write_text("kept")
    line = one_error_line(run("wireshark", "install", "--dir", str(file / under)))
    assert line == f"servoshark: error: {file}: not a directory"
    assert file.read_text() == "kept"
