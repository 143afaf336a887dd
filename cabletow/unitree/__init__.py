"""The Unitree A1's own low-level protocol (legged SDK 3.2 LowCmd / LowState over UDP)."""
