"""FAULT_EVENT messages for a node's fallback transitions: how the log shows a reaction.

A node calls :meth:`FallbackEvents.update` once per step with its current ``fallback`` name;
entering a fallback yields a ``fallback`` event, leaving it a ``recovered`` event.
"""

from __future__ import annotations

from cabletow import msgs
from cabletow.runtime.node import to_utime

FAULT_EVENT = "FAULT_EVENT"


class FallbackEvents:
    def __init__(self, process: str) -> None:
        self.process = process
        self.current = ""

    def update(self, t: float, fallback: str, detail: str = "") -> list[msgs.fault_event_t]:
        if fallback == self.current:
            return []
        out = []
        if self.current:
            out.append(self._event(t, "recovered", f"left {self.current}" + (f": {detail}" if detail and not fallback else "")))
        if fallback:
            out.append(self._event(t, "fallback", fallback + (f": {detail}" if detail else "")))
        self.current = fallback
        return out

    def _event(self, t: float, kind: str, detail: str) -> msgs.fault_event_t:
        m = msgs.fault_event_t()
        m.utime = to_utime(t)
        m.kind, m.process, m.detail, m.spec = kind, self.process, detail, ""
        return m
