"""Tests of the robot-to-robot link."""
