"""The files a command is to write, checked before any is opened: none is a file being read, none
is another of them, `-` is standard output, and no binary goes to a terminal.

Files are compared, not their names: `decode - -w F < F` reads F through standard input, and a
hard link or a symlink is another name of one file. A file is its device and inode (os.fstat of
what is open, os.stat of a path); one that is not there yet is known by its real path. Only
regular files have an inode to compare: writing a pipe, a terminal or /dev/null overwrites nothing.
"""
from __future__ import annotations

import os
import stat
import sys
from collections.abc import Sequence
from typing import NamedTuple

from analyzer.errors import UsageError

FileId = tuple[int, int]  # (st_dev, st_ino)


class Output(NamedTuple):
    option: str  # as given on the command line (-w, --mcap); "" where there is none (the TUI's prompt)
    path: str | None  # None (or ""): not asked for; "-": standard output
    kind: str  # what it holds (pcapng, MCAP), for the messages
    link: bool = False  # a symlink made at `path` (sim's ptys): the name itself, not where it leads
    not_stdout: str = ""  # why "-" cannot be standard output for it, if it cannot


def file_id(f: int | str) -> FileId | None:
    """The device and inode of a regular file, from an open fd or a path; None for anything else."""
    try:
        st = os.fstat(f) if isinstance(f, int) else os.stat(f)
    except (OSError, ValueError):
        return None
    return (st.st_dev, st.st_ino) if stat.S_ISREG(st.st_mode) else None


def node_id(path: str) -> FileId | None:
    """The device and inode of whatever `path` names: a serial port's device node too."""
    try:
        st = os.stat(path)
    except (OSError, ValueError):
        return None
    return st.st_dev, st.st_ino


def stream_id(stream: object) -> FileId | None:
    """file_id of an open stream (standard input or output), if it has a file under it."""
    try:
        return file_id(stream.fileno())  # type: ignore[attr-defined]
    except (AttributeError, OSError, ValueError):  # no fd (a test's stream, a closed one)
        return None


def check_outputs(outputs: Sequence[Output], reading: Sequence[FileId | None] = ()) -> None:
    """UsageError when an output is a file in `reading` (the captures', Capture.file_id; a live port's
    node), is the same file as another output, is a directory, or is binary on a terminal."""
    written: list[tuple[Output, set[object]]] = []
    for out in outputs:
        if not out.path:  # not asked for
            continue
        _check_one(out, out.path)
        keys = _keys(out, out.path)
        node = None if out.path == "-" else node_id(out.path)  # a port written to is the bus driven
        if any(fid in keys or fid == node for fid in reading if fid is not None):
            raise UsageError(f"{_named(out)} is the capture being read: write to another file")
        for other, their in written:
            if keys & their:
                if out.path == other.path == "-":
                    raise UsageError(f"{other.option} - and {out.option} -: only one can go to standard output")
                raise UsageError(f"{_named(out)} is the {other.kind} being written ({_named(other)}): "
                                 "give each output a file of its own")
        written.append((out, keys))


def check_stdout(reading: Sequence[FileId | None]) -> None:
    """UsageError when standard output is a capture being read (`decode F >> F`), as cat refuses it."""
    out = stream_id(sys.stdout)
    if out is not None and out in reading:
        raise UsageError("standard output is the capture being read: write to another file")


def cannot_write(path: str, e: OSError, error: type[Exception] = UsageError) -> Exception:
    """The one error line of a write to `path` that failed; but a closed pipe on standard output stays
    a BrokenPipeError: the reader went away (`| head`), which the CLI ends quietly, as for text."""
    if path == "-" and isinstance(e, BrokenPipeError):
        return e
    return error(f"{'standard output' if path == '-' else path}: cannot write: {e.strerror or e}")


def _check_one(out: Output, path: str) -> None:
    if path == "-":
        if out.not_stdout:
            raise UsageError(f"{_named(out)}: {out.not_stdout}; give a path")
        if sys.stdout.isatty():
            raise UsageError(f"{_named(out)} would write {out.kind} to the terminal; pipe it or give a file")
    elif not out.link and os.path.isdir(path):  # sim.ptys.check_link says what is in a link's way
        raise UsageError(f"{path}: is a directory")


def _keys(out: Output, path: str) -> set[object]:
    """What names the file `out` writes: its inode, where its path leads, the path itself."""
    if path == "-":
        fid = stream_id(sys.stdout)
        return {fid if fid is not None else "-"}
    folder, name = os.path.split(path)
    here = os.path.join(os.path.realpath(folder or "."), name)  # a symlink at `path` is not followed
    if out.link:
        return {here}
    fid = file_id(path)
    if fid is None and os.path.exists(path):  # a pipe, a terminal, /dev/null: nothing in it to overwrite
        return set()
    return {here, os.path.realpath(path), *([fid] if fid is not None else [])}


def _named(out: Output) -> str:
    return f"{out.option} {out.path}".lstrip()
