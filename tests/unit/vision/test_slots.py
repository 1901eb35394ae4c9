"""The hand-over slots and the shared-memory result block, without processes."""

from __future__ import annotations

import threading
from multiprocessing import shared_memory

import numpy as np

from drone_agent.vision.detectors.base import Detection
from drone_agent.vision.pipeline import LatestSlot, Layout, SharedResult


def test_latest_slot_drops_and_counts_never_queues() -> None:
    slot: LatestSlot[int] = LatestSlot()
    for i in range(5):
        slot.put(i)  # never waits
    assert slot.dropped == 4
    assert slot.take(0.0) == 4
    assert slot.take(0.0) is None  # nothing queued behind it


def test_latest_slot_wakes_a_waiting_consumer() -> None:
    slot: LatestSlot[str] = LatestSlot()
    got: list[str | None] = []
    t = threading.Thread(target=lambda: got.append(slot.take(5.0)))
    t.start()
    slot.put("frame")
    t.join(5.0)
    assert got == ["frame"]
    slot.close()
    assert slot.take(5.0) is None and slot.wait_empty(5.0)


def test_shared_result_round_trip_and_double_buffering() -> None:
    layout = Layout(max_det=4, max_jpeg=1024)
    shm = shared_memory.SharedMemory(create=True, size=layout.total)
    try:
        np.ndarray((8,), np.int64, shm.buf, 0)[:] = 0
        w = SharedResult(shm, layout)
        r = SharedResult(shm, layout)
        assert r.read() is None
        for k in range(3):
            dets = [Detection(1, 2, 3, 4 + k, 0.9), Detection(5, 6, 7, 8, 0.6)]
            w.write(
                {"frame_id": 10 + k, "capture_time": 123.5, "width": 64, "height": 48},
                "ssdlite",
                dets,
                b"\xff" * (k + 1),
            )
        res = r.read()
        assert res is not None
        assert (res.seq, res.frame_id, res.width, res.jpeg) == (3, 12, 64, b"\xff\xff\xff")
        assert res.detections[0] == Detection(1, 2, 3, 6, 0.9, detector="ssdlite")
        assert len(res.detections) == 2
        # An oversized image is dropped from the result, never written past the block.
        w.write({"frame_id": 99}, "ssdlite", [], b"\0" * 5000)
        res = r.read()
        assert res is not None and res.frame_id == 99 and res.jpeg == b""
        w.release()
        r.release()
    finally:
        shm.close()
        shm.unlink()
