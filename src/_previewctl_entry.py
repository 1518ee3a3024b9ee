"""The ``previewctl`` console command.

It lives outside the ``previewctl`` package, and imports nothing at module
level, so that a Ctrl-C while the package and numpy/scipy are still being
imported also ends with one line and exit code 130 instead of a traceback
(docs/reliability.md).
"""

import sys

__all__ = ["main"]


def main() -> int:
    """Import and run :func:`previewctl.cli.main`; a Ctrl-C during the import exits 130.

    A first Ctrl-C while the package is imported (0.3-2 s) is held until the import ends: one
    that landed inside a compiled module's initialization (numpy's, scipy's) would surface as
    another exception (``ImportError: initialization failed``) and can leave the interpreter to
    abort at exit. A second Ctrl-C acts at once; the failure it may cause is then reported as
    the interruption it is. The command itself holds Ctrl-C over the same kind of import
    (``previewctl._signals``).
    """
    try:
        import signal

        interrupted: list[int] = []

        def on_interrupt(signum: int, frame: object) -> None:
            interrupted.append(signum)
            if len(interrupted) > 1:
                raise KeyboardInterrupt

        previous = signal.signal(signal.SIGINT, on_interrupt)
        try:
            from previewctl.cli import main as run
        except Exception:
            if interrupted:
                raise KeyboardInterrupt from None
            raise
        finally:
            signal.signal(signal.SIGINT, previous)
        if interrupted:
            raise KeyboardInterrupt
        code = run()
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # done: a late Ctrl-C cannot change the outcome
        return code
    except KeyboardInterrupt:
        try:
            sys.stderr.write("previewctl: interrupted\n")
            sys.stderr.flush()
        except (OSError, ValueError):
            pass
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
