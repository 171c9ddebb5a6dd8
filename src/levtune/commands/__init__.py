"""Subcommands whose logic is more than parsing and rendering."""
