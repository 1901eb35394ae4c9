"""The vision process never outlives the agent that started it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import psutil
import pytest

pytestmark = pytest.mark.e2e

SCRIPT = """
import sys, time
from drone_agent.vision.capture import RenderSource, SyntheticScene
from drone_agent.vision.pipeline import PipelineConfig, VisionPipeline
pipe = VisionPipeline(RenderSource(SyntheticScene(), fps=5.0), PipelineConfig(detector="ssdlite"))
pipe.start()
print("started", flush=True)
seen = 0
while True:  # keep reading results, as the agent does, so the kill can land mid-read
    result = pipe.wait_result(newer_than=seen, timeout_s=0.05)
    if result is not None:
        seen = result.seq
"""


def test_vision_process_stops_when_its_agent_is_killed() -> None:
    agent = subprocess.Popen([sys.executable, "-c", SCRIPT], stdout=subprocess.PIPE, text=True)
    try:
        assert agent.stdout is not None
        assert agent.stdout.readline().strip() == "started"
        children = psutil.Process(agent.pid).children()
        assert children, "no vision process was started"
        os.kill(agent.pid, signal.SIGKILL)
        agent.wait(10)
        _gone, alive = psutil.wait_procs(children, timeout=10)
        assert not alive, f"orphan vision processes: {[p.pid for p in alive]}"
    finally:
        if agent.poll() is None:
            agent.kill()
