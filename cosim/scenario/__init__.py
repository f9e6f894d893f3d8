"""Scenario files: TOML schema, validation, resolution."""
