"""`servoshark wireshark install|print`: the Wireshark Lua dissector, generated from dissectors/.

`install` writes it as servoshark.lua into Wireshark's personal Lua plugin folder (or
--dir) and says where; `print` writes it to standard output.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from analyzer.errors import UsageError

FILENAME = "servoshark.lua"


def personal_plugins() -> Path:
    """Wireshark's personal Lua plugin folder (`tshark -G folders`, "Personal Lua Plugins")."""
    if sys.platform == "win32" and os.environ.get("APPDATA"):
        return Path(os.environ["APPDATA"]) / "Wireshark" / "plugins"
    return Path.home() / ".local" / "lib" / "wireshark" / "plugins"


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "wireshark",
        help="the Wireshark dissector, generated from servoshark's own",
        description="The Wireshark Lua dissector for this protocol, generated from servoshark's dissector\n"
        "registry and field table: protocol servoshark, every field as servoshark.<name> (the names\n"
        "of servoshark's filters), for pcapng of link type USER0 or upper-PDU.",
        epilog="Open a capture of serial reads with two passes, so that frames across reads are whole:\n"
        "  tshark -2 -r capture.pcapng",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    actions = p.add_subparsers(title="actions", metavar="ACTION", dest="action", required=True)
    install = actions.add_parser("install", help=f"write {FILENAME} into Wireshark's personal plugin folder",
                                 description=f"Write {FILENAME} into Wireshark's personal Lua plugin folder "
                                 f"({personal_plugins()}) or DIR, and say where.")
    install.add_argument("--dir", type=Path, metavar="DIR", help="write it here instead")
    install.set_defaults(func=_do_install)
    show = actions.add_parser("print", help="write the dissector to standard output")
    show.set_defaults(func=_do_print)


def _do_install(args: argparse.Namespace) -> int:
    from analyzer.output.lua import generate

    if str(args.dir) == "-":  # "-" is standard output everywhere, never a folder named "-"
        raise UsageError("--dir -: servoshark wireshark print writes it to standard output")
    folder = args.dir if args.dir is not None else personal_plugins()
    path = folder / FILENAME
    try:
        folder.mkdir(parents=True, exist_ok=True)
        path.write_text(generate(), encoding="utf-8")
    except (FileExistsError, NotADirectoryError):  # a file where the folder, or a folder above it, should be
        in_the_way = next(p for p in (folder, *folder.parents) if p.exists())
        raise UsageError(f"{in_the_way}: not a directory") from None
    except OSError as e:
        raise UsageError(f"{path}: {e.strerror or e}") from None
    print(f"wrote {path}; Wireshark loads it when it next starts (Help > About > Plugins lists it)")
    return 0


def _do_print(args: argparse.Namespace) -> int:
    from analyzer.output.lua import generate

    sys.stdout.write(generate())
    return 0
