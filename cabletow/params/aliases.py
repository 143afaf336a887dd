"""``--set`` keys that set the same parameter of several processes at once: the one table.

``cabletow sim --set observer.epsilon=0.1`` sets ε of both robots' observers; the log records
each process's resulting parameters, not the alias.
"""

from __future__ import annotations

ALIASES: dict[str, tuple[str, ...]] = {
    "observer.enabled": ("quadruped_observer.observer.enabled", "quadrotor_observer.observer.enabled"),
    "observer.epsilon": ("quadruped_observer.observer.epsilon", "quadrotor_observer.observer.epsilon"),
}
"""Alias -> the ``PROCESS.PATH`` keys it stands for."""


def expand(key: str) -> tuple[str, ...]:
    """The ``PROCESS.PATH`` keys ``key`` stands for (itself if it is no alias)."""
    return ALIASES.get(key, (key,))
