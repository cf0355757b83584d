"""Scenario simulator: routes, sensor error models, byte-level recording (issue 4)."""
