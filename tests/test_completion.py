"""`servoshark completion bash|zsh`: scripts made from the parser, that the shell accepts and that complete."""
import re
import subprocess

import pytest

from analyzer.cli import build_parser
from analyzer.commands.completion import _options, _subcommands

from conftest import one_error_line


@pytest.fixture(scope="module")
def bash_script(tmp_path_factory):
    from conftest import servoshark

    result = servoshark("completion", "bash")
    assert result.returncode == 0, result.stderr
    path = tmp_path_factory.mktemp("completion") / "servoshark.bash"
    path.write_bytes(result.stdout)
    return path


def complete(script, *words: str) -> list[str]:
    """What bash offers for the last of `words` (the command line typed so far, cursor at its end)."""
    line = " ".join(f"'{w}'" for w in ("servoshark", *words))
    program = f"source '{script}'; COMP_WORDS=({line}); COMP_CWORD={len(words)}; _servoshark; " \
              'printf "%s\\n" "${COMPREPLY[@]}"'
    result = subprocess.run(["bash", "-c", program], capture_output=True, timeout=60)
    assert result.returncode == 0 and result.stderr == b"", result.stderr
    return result.stdout.decode().split()


def test_bash_accepts_it(bash_script):
    result = subprocess.run(["bash", "-n", str(bash_script)], capture_output=True, timeout=60)
    assert result.returncode == 0, result.stderr


def test_bash_completes_subcommands(bash_script):
    assert "decode" in complete(bash_script, "de")
    assert complete(bash_script, "dec") == ["decode"]
    assert complete(bash_script, "--deb") == ["--debug"]
    assert set(complete(bash_script, "")) >= set(_subcommands(build_parser()))


def test_bash_completes_options_and_choices(bash_script):
    assert complete(bash_script, "decode", "--fo") == ["--follow", "--format"]
    assert complete(bash_script, "decode", "bus.pcapng", "--format", "j") == ["jsonl", "json"]
    assert complete(bash_script, "check", "--fail-on", "") == ["info", "warning", "error"]
    assert complete(bash_script, "completion", "") == ["bash", "zsh"]
    assert complete(bash_script, "diff", "--no-t") == ["--no-timing"]


def test_every_option_of_every_subcommand_is_in_both(cli, bash_script):
    zsh = cli("completion", "zsh").stdout.decode()
    text = bash_script.read_text()
    for name, (_, sub) in _subcommands(build_parser()).items():
        block = text.split(f"        {name})\n")[1].split("            ;;")[0]
        strings = [s for action in _options(sub) for s in action.option_strings]
        assert re.search(r'opts="([^"]*)"', block)[1].split() == strings
        assert f"        {name}) _arguments" in zsh
        assert all(f"'{s}[" in zsh.split(f"        {name}) _arguments")[1].split(" ;;")[0] for s in strings)


def test_zsh_script_is_well_formed(cli):
    zsh = cli("completion", "zsh").stdout.decode()
    assert zsh.startswith("#compdef servoshark\n") and zsh.rstrip().endswith('_servoshark "$@"')
    for line in zsh.splitlines():
        assert line.count("'") % 2 == 0, line  # every spec quoted whole
    assert "'--format[output format]:format:(text jsonl json csv fields)'" in zsh


def test_unknown_shell(cli):
    assert "invalid choice" in one_error_line(cli("completion", "fish"))
