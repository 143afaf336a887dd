"""Tests of the A1 low-level protocol."""
