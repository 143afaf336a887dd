"""Shared fixtures for the quadruped MPC tests."""

import numpy as np
import pytest

from cabletow.models import a1
from cabletow.types import BaseState


def _stand_base(t: float = 0.0, **kw) -> BaseState:
    fields = dict(t=t, quat_wxyz=np.array([1.0, 0, 0, 0]), p_world=np.array([0.0, 0.0, 0.30]),
                  v_world=np.zeros(3), omega_body=np.zeros(3),
                  q=a1.STAND_JOINT_POSITIONS_RAD.copy(), dq=np.zeros(12),
                  contact=np.ones(4, dtype=bool))
    fields.update(kw)
    return BaseState(**fields)


@pytest.fixture
def stand_base():
    """Factory: a BaseState of the A1 standing at the origin (fields overridable)."""
    return _stand_base
