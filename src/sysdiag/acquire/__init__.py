"""Acquisition sources: simulation, file import, serial streaming; checks and repairs."""
