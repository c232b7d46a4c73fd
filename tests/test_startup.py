"""What each command imports at start-up: only what it uses (python -X importtime of the real CLI).

Every run builds every subcommand's parser, so a module imported at the top of a subcommand's
file is paid by all of them; these tests name the heavy modules a command must not load.
"""
import subprocess
import sys

import pytest

from analyzer.commands import check, common, diff
from analyzer.diff import WRITERS
from analyzer.output.report import SINKS
from analyzer.sources import formats

from conftest import ROOT

CAPTURE = "captures/polling.pcapng"  # 60 frames
# What a command's work needs, none of it needed to build the parsers.
WORK = ("analyzer.filters", "analyzer.rules", "analyzer.pipeline", "analyzer.sources", "analyzer.output.pcapng",
        "analyzer.output.mcap", "dissectors", "construct", "mcap", "lz4", "zstandard", "serial", "textual",
        "asyncio", "foxglove")
# What a plain decode of a file does not use: a filter (-Y), the writers (-w, export), the other sinks, the view.
NOT_DECODE = ("analyzer.filters", "analyzer.output.pcapng", "analyzer.output.mcap", "analyzer.output.jsonl",
              "analyzer.output.fields", "analyzer.tui", "analyzer.sim.master", "mcap", "lz4", "zstandard",
              "textual", "asyncio", "foxglove")


def _imported(*argv: str) -> set[str]:
    """The modules a run imports beyond the interpreter's own start-up."""
    result = subprocess.run([sys.executable, "-X", "importtime", *argv], capture_output=True, text=True,
                            cwd=ROOT, timeout=120)
    assert result.returncode == 0, result.stderr
    return {line.rpartition("|")[2].strip() for line in result.stderr.splitlines()
            if line.startswith("import time:")}


@pytest.fixture(scope="module")
def startup() -> set[str]:
    return _imported("-c", "pass")


def imported(startup: set[str], *args: str) -> set[str]:
    return _imported("-m", "analyzer", *args) - startup


def loaded(modules: set[str], names: tuple[str, ...]) -> list[str]:
    """Which of `names` (a package stands for its submodules too) are among `modules`."""
    return [n for n in names if any(m == n or m.startswith(n + ".") for m in modules)]


def test_version_imports_only_the_version(startup):
    modules = imported(startup, "--version")
    assert {m for m in modules if m.startswith("analyzer")} - {"analyzer._core"} == {
        "analyzer", "analyzer.cli", "analyzer.errors", "analyzer.core"}
    assert loaded(modules, WORK) == []


@pytest.mark.parametrize("args", [("completion", "bash"), ("completion", "zsh"), ("--help",), ("decode", "--help")])
def test_parsers_import_none_of_the_work(startup, args):
    modules = imported(startup, *args)
    assert "analyzer.commands.common" in modules  # the parsers were built (import_module is not logged)
    assert loaded(modules, WORK) == []


@pytest.mark.parametrize("args", [(), ("-t", "d", "-V")])
def test_decode_imports_what_it_decodes_with(startup, args):
    modules = imported(startup, "decode", *args, CAPTURE)
    assert loaded(modules, ("analyzer.pipeline", "analyzer.rules", "dissectors")) == [
        "analyzer.pipeline", "analyzer.rules", "dissectors"]
    assert loaded(modules, NOT_DECODE) == []


def test_a_filter_or_a_writer_is_imported_when_asked_for(startup, tmp_path):
    modules = imported(startup, "decode", "-Y", "servo == 1", "-w", str(tmp_path / "out.pcapng"), CAPTURE)
    assert loaded(modules, ("analyzer.filters", "analyzer.output.pcapng")) == [
        "analyzer.filters", "analyzer.output.pcapng"]


def test_the_parsers_name_what_the_commands_have():
    """The parsers list the formats without importing what implements them: the lists must agree."""
    assert common.FORMATS == tuple(name for name, _ in formats())
    assert check.FORMATS == tuple(SINKS)
    assert diff.FORMATS == tuple(WRITERS)


def test_export_to_pcapng_imports_no_mcap(startup, tmp_path):
    modules = imported(startup, "export", CAPTURE, "--pcapng", str(tmp_path / "out.pcapng"))
    assert loaded(modules, ("analyzer.output.pcapng", "mcap", "lz4", "zstandard", "foxglove")) == [
        "analyzer.output.pcapng"]
