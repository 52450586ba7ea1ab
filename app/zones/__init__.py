"""Zones in the service: their configuration, the runtime fed by positions, persistence."""
