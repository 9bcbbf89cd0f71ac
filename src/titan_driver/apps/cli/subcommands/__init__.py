"""Subcommands of ``titan``, discovered: each module exposes ``add_subparser(subparsers)``.

A module sets ``func`` with ``set_defaults(func=...)``; ``func(args)`` returns the exit code.
A subcommand whose optional dependency is missing must still register and explain itself when run.
"""
