"""Command-line shell: parse options, call one function per stage, map errors to exit codes."""
