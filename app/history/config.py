"""``[history]``: what the history database keeps and for how long."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field


class HistoryConfig(BaseModel):
    """Positions downsampled to ``rate_hz`` plus every zone event, kept by age and size."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    enabled: bool = Field(True, description="false: no database, the history endpoints 503")
    rate_hz: float = Field(5.0, gt=0, le=60, description="positions stored per second and "
                           "track (the chip's frames are downsampled to this)")
    retention_days: float = Field(30.0, gt=0, le=3650, description="older rows are deleted")
    max_mb: float = Field(200.0, ge=1, le=100_000, description="the database is trimmed, "
                          "oldest positions first, to stay under this size")
    path: Path | None = Field(None, description="database file (default "
                              "<state dir>/history.sqlite3)")
