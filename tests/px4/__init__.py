"""Tests of frames, the PX4 emulator and px4_link."""
