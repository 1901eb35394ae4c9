"""Draw the detections on a frame for the ground station (``drone_agent.jpeg`` encodes it)."""

from __future__ import annotations

from collections.abc import Sequence

import cv2

from drone_agent.vision.detectors.base import Detection, Frame

BOX_BGR = (0, 0, 255)


def annotate(frame: Frame, detections: Sequence[Detection], caption: str = "") -> Frame:
    """Boxes and scores drawn onto ``frame`` in place (it is the pipeline's own copy); returns it."""
    for d in detections:
        p1 = (round(d.x1), round(d.y1))
        p2 = (round(d.x2), round(d.y2))
        cv2.rectangle(frame, p1, p2, BOX_BGR, 2)
        cv2.putText(
            frame, f"{d.score:.2f}", (p1[0], max(p1[1] - 4, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.45, BOX_BGR, 1
        )
    if caption:
        cv2.putText(
            frame, caption, (8, frame.shape[0] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1
        )
    return frame
