"""The rejection logs' rate limit (gdpsr_env.ros.throttle): one due line per key per period."""

from __future__ import annotations

from gdpsr_env.ros import throttle
from gdpsr_env.ros.throttle import Throttle


def test_one_line_per_key_per_period(monkeypatch):
    clock = [100.0]
    monkeypatch.setattr(throttle.time, "monotonic", lambda: clock[0])
    t = Throttle(5.0)
    assert t.due("a") and t.due("b")
    assert not t.due("a") and not t.due("b")
    clock[0] += 4.9
    assert not t.due("a")
    clock[0] += 0.2
    assert t.due("a") and not t.due("a") and t.due("b")
