"""Subcommands of the `karel` CLI, one module per area; each exposes `register(subparsers)`."""
