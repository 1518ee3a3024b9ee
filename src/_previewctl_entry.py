"""The ``previewctl`` console command.

It lives outside the ``previewctl`` package, and imports nothing at module
level, so that a Ctrl-C while the package and numpy/scipy are still being
imported also ends with one line and exit code 130 instead of a traceback
(docs/reliability.md).
"""

import sys

__all__ = ["main"]


def main() -> int:
    """Import and run :func:`previewctl.cli.main`; a Ctrl-C during the import exits 130."""
    try:
        import signal

        from previewctl.cli import main as run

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
