"""The running service without its web layer: sources, acquisition, hub, state, metrics."""
