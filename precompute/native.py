"""Calls into OpenEXR's C++ core, whose complaints about a damaged file go straight to the process's
stdout and stderr.

:func:`exr_call` captures those lines (file descriptors 1 and 2, where C++ writes) so that a front end's
one ``error:`` line stays the only line, and turns them into the exception: a read OpenEXR complained
about, even one that returned, may hold zeros for its damaged chunks, so it is a failure. Standard
library only.
"""
from __future__ import annotations

import os
import sys
import tempfile

#: The descriptors the C++ core writes to: stdout (its warnings) and stderr (its errors).
NATIVE_STREAMS = (1, 2)


class NativeError(RuntimeError):
    """OpenEXR reported a problem on stdout or stderr; the message is its first line."""


def _flush_python_streams() -> None:
    for stream in (sys.stdout, sys.stderr):
        if stream is not None:
            stream.flush()


def exr_call(function, *args, **kwargs):
    """``function(*args, **kwargs)`` with the C++ output captured; raises :class:`NativeError` with what it
    said, or the function's own exception with that line appended."""
    try:
        sink = tempfile.TemporaryFile()  # closed below, once the descriptors are back
    except OSError:  # no writable temporary folder: the lines cannot be held, the call still runs
        return function(*args, **kwargs)
    try:
        saved = [os.dup(fd) for fd in NATIVE_STREAMS]
    except OSError:  # a stream closed: nothing to protect
        sink.close()
        return function(*args, **kwargs)
    _flush_python_streams()
    with sink:
        for fd in NATIVE_STREAMS:
            os.dup2(sink.fileno(), fd)
        try:
            result, failure = function(*args, **kwargs), None
        except Exception as exc:  # the binding's bare RuntimeErrors, with the lines read below
            result, failure = None, exc
        finally:
            _flush_python_streams()  # what the binding printed through Python's streams
            for fd, copy in zip(NATIVE_STREAMS, saved, strict=True):
                os.dup2(copy, fd)
                os.close(copy)
        sink.seek(0)
        said = [line.strip() for line in sink.read().decode("utf-8", "replace").splitlines() if line.strip()]
    if failure is not None:
        if said:
            raise NativeError(f"{failure}: {said[0]}") from failure
        raise failure
    if said:
        raise NativeError(said[0])
    return result
