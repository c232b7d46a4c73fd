"""A capture from which nothing could be read: no bytes at all, or bytes and not one frame in them.

A check of nothing is no pass (exit 2, one error line); decode and stats say what was not found.
"""
from __future__ import annotations

import json
import random

import pytest

from analyzer.sources.pcapng import PcapngWriter

from conftest import ROOT, one_error_line

PING = bytes.fromhex("124c01010060")


def _random_bytes() -> bytes:
    """Noise with no frame header in it, so not one frame can be cut from it."""
    noise = bytes(b for b in random.Random(16).randbytes(6000) if b not in (0x12, 0x05))[:4000]
    assert len(noise) == 4000
    return noise


def _quiet_pcapng(path) -> None:
    """A whole pcapng, its section header and interface, with no packet."""
    with PcapngWriter(open(path, "wb")):
        pass
    assert path.stat().st_size > 0


@pytest.fixture
def nothing(tmp_path):
    """name -> (path, what was read): the captures of nothing."""
    noise = tmp_path / "random.bin"
    noise.write_bytes(_random_bytes())
    cut = tmp_path / "four.pcapng"
    cut.write_bytes((ROOT / "captures" / "polling.pcapng").read_bytes()[:4])
    quiet = tmp_path / "quiet.pcapng"
    _quiet_pcapng(quiet)
    comments = tmp_path / "comments.txt"
    comments.write_text("# the bus was quiet\n\n")
    return {"null": ("/dev/null", "no bytes read"),
            "random": (str(noise), "no frame in its 4000 bytes (noise, or not this protocol)"),
            "cut": (str(cut), "no bytes read"),
            "quiet": (str(quiet), "no bytes read"),
            "comments": (str(comments), "no bytes read")}


@pytest.mark.parametrize("name", ["null", "random", "cut", "quiet", "comments"])
@pytest.mark.parametrize("form", [[], ["--format", "json"], ["--format", "junit"]], ids=["text", "json", "junit"])
def test_check_of_nothing_is_an_error_not_a_pass(cli, nothing, name, form):
    path, what = nothing[name]
    result = cli("check", path, "--fail-on", "warning", *form)
    assert result.returncode == 2 and result.stdout == b""  # no report that could be taken for a pass
    error = f"servoshark: error: {path}: {what}: there is nothing to check"
    if name == "cut":  # the reader's own warning says why: it comes first
        assert result.stderr.decode().splitlines()[-1] == error
    else:
        assert one_error_line(result) == error


def test_check_of_empty_stdin_is_an_error(cli):
    assert one_error_line(cli("check", "-", input=b"")) == (
        "servoshark: error: <stdin>: no bytes read: there is nothing to check")


@pytest.mark.parametrize("name", ["null", "random", "quiet"])
def test_decode_and_stats_of_nothing_warn_and_pass(cli, nothing, name):
    path, what = nothing[name]
    warning = f"servoshark: warning: {path}: {what}"
    decoded = cli("decode", path, "-q")
    assert decoded.returncode == 0 and decoded.stderr.decode().splitlines() == [warning]
    assert decoded.stdout.decode().startswith(f"{path}: 0 frames")
    stats = cli("stats", path, "--format", "json")
    assert stats.returncode == 0 and stats.stderr.decode().splitlines() == [warning]
    assert json.loads(stats.stdout)["frames"] == 0


def test_one_frame_is_something_to_check(cli, tmp_path):
    path = tmp_path / "one.bin"
    path.write_bytes(_random_bytes() + PING)
    result = cli("check", str(path), "--format", "json")
    assert result.returncode == 0, result.stderr  # the noise before it is the capture's edge, info
    assert json.loads(result.stdout)["frames"] == 1
