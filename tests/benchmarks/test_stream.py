"""benchmarks/stream.py: the frame rate while a task runs, and the network's goals off the needle."""

from __future__ import annotations

import math

import numpy as np

from benchmarks.stream import next_target, running_rate
from benchmarks.table1.targets import NEAR_PX


def test_running_rate_counts_the_frames_of_the_running_spans_only() -> None:
    # state messages: idle from 0, running from 1 to 3, idle from 3, running from 4 to the end (6)
    states = [(0.0, False), (1.0, True), (2.0, True), (3.0, False), (4.0, True)]
    arrivals = np.array([0.5, 1.0, 1.5, 2.9, 3.0, 3.5, 4.2, 5.9, 6.0])  # 6.0: at the end, not before it
    out = running_rate(arrivals, states, 6.0)
    assert out == {"running_s": 4.0, "running_frames": 5}  # 1.0, 1.5, 2.9 and 4.2, 5.9
    assert running_rate(arrivals, [(0.0, False)], 6.0) == {"running_s": 0.0, "running_frames": 0}


def test_near_targets_lie_away_from_the_port_and_on_the_image() -> None:
    tip, port = np.array([320.0, 240.0]), np.array([300.0, -100.0])  # the needle enters from the top
    away = (tip - port) / np.linalg.norm(tip - port)
    for k in range(6):
        uv = np.array(next_target(k, {"tip_uv": tip.tolist(), "port_uv": port.tolist()}, True, (640, 480)))
        assert math.isclose(float(np.linalg.norm(uv - tip)), NEAR_PX, rel_tol=1e-9)
        assert float((uv - tip) @ away) >= -1e-9  # never toward the port, where the shaft lies
    edge = next_target(1, {"tip_uv": [630.0, 240.0], "port_uv": [100.0, 240.0]}, True, (640, 480))
    assert edge[0] <= 0.85 * 640  # kept on the image
    assert next_target(3, None, True, (640, 480)) == next_target(1, None, False, (640, 480))  # far targets
