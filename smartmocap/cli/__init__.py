"""Command-line interface: ``smartmocap <command>``; one module per command."""
