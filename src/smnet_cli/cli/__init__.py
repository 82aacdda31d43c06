"""The command-line layer: thin Typer commands over the library. Only this layer exits the process."""


def main() -> None:
    """The `smnet` entry point. Stop signals are routed before the heavy imports (Typer, rich,
    numpy: ~0.3 s), so a Ctrl-C or SIGTERM even then ends the run with 130/143 and no traceback."""
    from smnet_cli import interrupts

    interrupts.install(process=True)
    try:
        from smnet_cli.cli.app import main as run
    except KeyboardInterrupt:  # Interrupted/Terminated during start-up: nothing was written
        raise SystemExit(128 + (interrupts.pending() or 2)) from None
    run()
