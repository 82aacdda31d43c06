"""The command-line layer: thin Typer commands over the library. Only this layer exits the process."""


def main() -> None:
    """The `smnet` entry point. Stop signals are routed before the heavy imports (Typer, rich,
    numpy: ~0.3 s), so a Ctrl-C or SIGTERM even then ends the run with 130/143 and no traceback.
    The raise can land in code that wraps it (a dataclass's `__set_name__` turns it into a
    RuntimeError), so any failure of the imports after a stop signal counts as that stop."""
    from smnet_cli import interrupts

    interrupts.install(process=True)
    try:
        from smnet_cli.cli.app import main as run
    except BaseException as exc:  # a stop during start-up: nothing was written
        signum = interrupts.pending()
        if signum is None and isinstance(exc, KeyboardInterrupt):
            signum = 2
        if signum is None:
            raise
        raise SystemExit(128 + signum) from None
    run()
