"""The command-line layer: thin Typer commands over the library. Only this layer exits the process."""
