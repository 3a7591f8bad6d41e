"""The browser teleoperation server (viser)."""
