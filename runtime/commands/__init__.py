"""Subcommands of the npmo command line, one module each."""
