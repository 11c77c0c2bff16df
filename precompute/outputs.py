"""Writing an output so that nothing is lost: a unique temporary file beside it, renamed onto it as the only commit.

Two runs writing the same output each write their own temporary file (``.NAME.<random>.partial``, hidden,
in the output's folder so that the rename stays on one file system and is atomic); whichever renames last
wins, and both leave a complete file. A user's own ``NAME.partial`` is never touched. Any failure, Ctrl-C
(SIGINT) and the signals ``timeout``, systemd and SLURM send (SIGTERM, SIGHUP) remove the temporary file
and leave the output as it was. Standard library only.
"""
from __future__ import annotations

import contextlib
import os
import signal
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

#: The catchable signals that end a run during a write: each removes the temporary file first.
ENDING_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name))


class Terminated(KeyboardInterrupt):
    """A run ended by a signal other than Ctrl-C; ``signum`` says which (the exit status is 128 + signum)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def temporary_beside(path: Path) -> Path:
    """A new, empty, uniquely named file in ``path``'s folder (raises OSError where none can be made)."""
    handle, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".partial")
    os.close(handle)
    return Path(name)


def _default_mode() -> int:
    """The permissions a new file gets under this process's umask (mkstemp's are 0600)."""
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask


@contextlib.contextmanager
def _ending_signals_raise() -> Iterator[None]:
    """SIGTERM and SIGHUP raise :class:`Terminated` inside the block (main thread only: elsewhere Python
    cannot set handlers, and the previous handlers stay)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminate(signum, frame):
        raise Terminated(signum)

    previous = {signum: signal.signal(signum, terminate) for signum in ENDING_SIGNALS}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


@contextlib.contextmanager
def replacing(path) -> Iterator[Path]:
    """Write an output under a unique temporary name beside ``path``; move it onto ``path`` only when the
    block completes. Every other exit (an exception, SIGINT, SIGTERM, SIGHUP) removes the temporary file
    and leaves ``path`` as it was."""
    path = Path(path)
    with _ending_signals_raise():
        partial = temporary_beside(path)
        try:
            yield partial
            os.chmod(partial, _default_mode())
            partial.replace(path)
        finally:
            partial.unlink(missing_ok=True)
