"""cabletow: a Unitree A1 and a PX4 micro quadrotor towing one payload by cables.

Observer-based distributed MPC (see ../shared/paper). The library holds the pure algorithms
(nodes); ``processes/`` holds the thin shells that wire them to LCM.
"""

__version__ = "0.1.0"
