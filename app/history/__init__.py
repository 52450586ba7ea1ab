"""History: positions and zone events in an embedded SQLite database, and queries on it."""
