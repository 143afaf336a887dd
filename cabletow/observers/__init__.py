"""Disturbance observers of the paper's section III-C (equations (6), (7))."""

from cabletow.observers.disturbance import HighGainObserver, HighGainParams

__all__ = ["HighGainObserver", "HighGainParams"]
