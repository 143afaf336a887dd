"""``--set`` keys that set the same fact in several processes at once: the one table.

``cabletow sim --set observer.epsilon=0.1`` sets ε of both robots' observers;
``--set cable.quadruped.length=1.2`` lengthens the sim's cable (the scenario key, itself one of
its targets) and the tether the quadruped's mission knows it carries. A target set explicitly on
the same command line wins over the alias (``--set quadruped_mpc.mission.tether_length_m=1.0``
with it: a robot that believes its tether shorter than it is). The log records each process's
resulting parameters and the resulting scenario, not the alias.
"""

from __future__ import annotations

ALIASES: dict[str, tuple[str, ...]] = {
    "observer.enabled": ("quadruped_observer.observer.enabled", "quadrotor_observer.observer.enabled"),
    "observer.epsilon": ("quadruped_observer.observer.epsilon", "quadrotor_observer.observer.epsilon"),
    "cable.quadruped.length": ("cable.quadruped.length", "quadruped_mpc.mission.tether_length_m"),
}
"""Alias -> the keys it stands for: ``PROCESS.PATH`` keys, or a scenario key (the sim plant's)."""


def expand(key: str) -> tuple[str, ...]:
    """The keys ``key`` stands for (itself if it is no alias)."""
    return ALIASES.get(key, (key,))
