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

    A Ctrl-C that lands inside an extension module's import can surface as another exception
    (numpy turns the interrupted import of its C parts into an ``ImportError``); a flag set by the
    signal handler tells such a failure from a real one.
    """
    interrupted = False
    try:
        import signal

        def on_interrupt(signum: int, frame: object) -> None:
            nonlocal interrupted
            interrupted = True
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
