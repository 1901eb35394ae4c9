"""Child processes that never outlive their parent."""

from __future__ import annotations

import ctypes
import logging
import signal
import subprocess
import sys
from collections.abc import Sequence
from typing import Any

log = logging.getLogger(__name__)

_PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """Linux: when the parent dies (even by SIGKILL), this process gets SIGTERM. Elsewhere: nothing."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


def spawn_child(args: Sequence[str]) -> subprocess.Popen[bytes]:
    preexec = die_with_parent if sys.platform.startswith("linux") else None
    return subprocess.Popen(list(args), preexec_fn=preexec)


def stop_child(child: subprocess.Popen[bytes], timeout_s: float = 5.0) -> int:
    """SIGTERM, then SIGKILL if it does not stop in time; returns its exit status."""
    if child.poll() is None:
        child.terminate()
        try:
            child.wait(timeout_s)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait(timeout_s)
    return child.returncode


def join_or_terminate(proc: Any, timeout_s: float, what: str) -> None:
    """Wait for a ``multiprocessing`` process that was asked to stop; terminate it if it will not."""
    proc.join(timeout_s)
    if proc.is_alive():
        log.warning("%s did not stop in %.1f s; terminating it", what, timeout_s)
        proc.terminate()
        proc.join(timeout_s)
