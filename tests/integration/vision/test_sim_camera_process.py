"""The simulated camera in a process of its own: frames reach the reader whole and in order, the
stream ends when the camera stops, and the camera leaves when the process that owns it is gone."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from drone_agent.sim.camera_process import ProcessRenderSource
from drone_agent.vision.capture import CameraError

DEADLINE_S = 60.0


@dataclass(frozen=True)
class Counter:
    """Frame i is filled with i % 251 (picklable: it runs in the camera's process)."""

    def __call__(self, i: int) -> np.ndarray:
        return np.full((36, 64, 3), i % 251, np.uint8)


def test_frames_arrive_whole_in_order_and_the_stream_ends_on_stop() -> None:
    source = ProcessRenderSource(Counter(), 64, 36, fps=50.0)
    source.start()
    try:
        source.open()
        values = []
        for _ in range(10):
            frame = source.read()
            assert frame is not None and frame.shape == (36, 64, 3)
            assert frame.min() == frame.max(), "a frame mixed two renders"
            values.append(int(frame[0, 0, 0]))
        assert values == sorted(values) and len(set(values)) == 10, values
        source.stop()
        deadline = time.monotonic() + DEADLINE_S
        while source.read() is not None:  # what was rendered before the stop, then the end
            assert time.monotonic() < deadline, "the stream did not end after stop()"
    finally:
        source.close()
        source.stop()


def test_reading_a_camera_that_was_never_started_is_a_camera_error() -> None:
    with pytest.raises(CameraError, match="not started"):
        ProcessRenderSource(Counter(), 64, 36).open()


@pytest.mark.parametrize("lock_held", [False, True])
def test_the_camera_leaves_when_its_owner_is_killed(tmp_path: Path, lock_held: bool) -> None:
    """Also when a process that died held the frame event's lock (a vision process stopped, then
    killed, in the middle of a wait): the camera's next signal then blocks for good."""
    pid_file = tmp_path / "camera.pid"
    owner = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(f"""
            import time
            from pathlib import Path
            from tests.integration.vision.test_sim_camera_process import Counter
            from drone_agent.sim.camera_process import ProcessRenderSource
            s = ProcessRenderSource(Counter(), 64, 36, fps=20.0)
            s.start()
            if {lock_held!r}:
                s._new._cond.acquire()  # multiprocessing.Event's own lock, never released
            Path({str(pid_file)!r}).write_text(str(s.pid))
            time.sleep(600)
        """)],
        cwd=Path(__file__).resolve().parents[3],
    )  # fmt: skip
    try:
        deadline = time.monotonic() + DEADLINE_S
        while not (pid_file.exists() and pid_file.read_text()):
            assert time.monotonic() < deadline and owner.poll() is None, "the owner did not start its camera"
            time.sleep(0.05)
        camera = int(pid_file.read_text())
        assert Path(f"/proc/{camera}").exists()
        owner.kill()
        owner.wait(DEADLINE_S)
        while Path(f"/proc/{camera}").exists() and "Z" not in _state(camera):
            assert time.monotonic() < deadline + DEADLINE_S, "the camera outlived its owner"
            time.sleep(0.1)
    finally:
        owner.kill()


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except OSError:
        return "Z"
