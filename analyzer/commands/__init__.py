"""Subcommands: one module each, with add_subparser(subparsers) and _do_<name>(args)."""
