"""`python -m karel_cli ...` runs the same command line as `karel ...`."""

from karel_cli.app import entry_point

entry_point()
