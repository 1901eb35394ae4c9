"""Child processes that never outlive their parent."""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import signal
import subprocess
import sys
import threading
import time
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


def watch_parent(parent_pid: int, what: str, shm_name: str | None = None) -> None:
    """In a thread of its own: leave at once when ``parent_pid`` is no longer the parent, even
    killed by SIGKILL, removing ``shm_name`` (the shared area nobody is left to remove).

    A thread and ``os._exit``: a process that died while holding the lock inside a
    ``multiprocessing`` Event shared with this one leaves every thread that touches the Event
    blocked for good, so a check between two steps of the work would never be reached and an
    orderly exit never finish. Polling, not PR_SET_PDEATHSIG, which fires when the *thread* that
    started the process exits.
    """

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        log.warning("%s: the agent is gone; exiting", what)
        if shm_name is not None:
            from multiprocessing import shared_memory

            with contextlib.suppress(OSError):
                shared_memory.SharedMemory(name=shm_name).unlink()
        os._exit(0)

    threading.Thread(target=watch, name=f"{what}-orphan-watch", daemon=True).start()


def join_or_terminate(proc: Any, timeout_s: float, what: str) -> None:
    """Wait for a ``multiprocessing`` process that was asked to stop; terminate it if it will not."""
    proc.join(timeout_s)
    if proc.is_alive():
        log.warning("%s did not stop in %.1f s; terminating it", what, timeout_s)
        proc.terminate()
        proc.join(timeout_s)
