"""Simulator: worlds of landmarks, vehicles, sensors and scenarios."""
