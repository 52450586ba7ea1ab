"""``GET /api/history*``: positions and zone events from the history database.

Times are Unix seconds: ``until`` defaults to now and ``since`` to one hour before
``until``. Rows reach the database within about a second (the writer's batch interval).
"""

from __future__ import annotations

import asyncio
import time
from typing import Any, Literal

from fastapi import APIRouter, Query, Request
from fastapi.responses import JSONResponse, StreamingResponse
from pydantic import BaseModel, Field

from app.history.queries import HistoryUnavailable
from app.web.errors import error_response, error_responses

router = APIRouter(tags=["history"])

LATEST_S = 4_102_444_800.0
"""2100-01-01: times beyond are typing mistakes (milliseconds sent as seconds)."""
MAX_OCCUPANCY_S = 366 * 86_400.0

_ERRORS = error_responses(422, 503)
Since = Query(None, ge=0, le=LATEST_S, description="start, Unix s (default until - 1 h)")
Until = Query(None, ge=0, le=LATEST_S, description="end (exclusive), Unix s (default now)")


class PositionRowOut(BaseModel):
    t: float = Field(description="Unix time, s")
    track: int
    x_mm: int
    y_mm: int
    sigma_mm: int | None


class EventRowOut(BaseModel):
    t: float = Field(description="Unix time, s")
    zone: str
    event: Literal["entered", "left", "occupied", "cleared"]
    track: int | None
    cause: str
    reason: str


class RangeOut(BaseModel):
    since: float = Field(description="start of the range, Unix s")
    until: float = Field(description="end of the range (exclusive), Unix s")


class HistoryPageOut(RangeOut):
    positions: list[PositionRowOut] = Field(description="downsampled to [history] rate_hz")
    events: list[EventRowOut]
    next_since: float | None = Field(description="pass as since (same until) for the next "
                                     "page; null: this is the last one")


class HeatCellOut(BaseModel):
    x_mm: int = Field(description="cell's corner with the smallest x and y, mm")
    y_mm: int
    seconds: float = Field(description="time a track spent in the cell")


class HeatmapOut(RangeOut):
    cell_mm: int
    total_s: float
    cells: list[HeatCellOut] = Field(description="cells with any time, others are 0")


class HourOut(BaseModel):
    start: int = Field(description="the hour's start, Unix s (a multiple of 3600)")
    occupied_s: float
    share: float = Field(description="occupied_s over the part of the hour in the range")


class ZoneOccupancyOut(BaseModel):
    id: str
    name: str
    occupied_s: float
    share: float = Field(description="occupied share of the whole range (up to now)")
    hours: list[HourOut]


class OccupancyOut(RangeOut):
    zones: list[ZoneOccupancyOut]


def _invalid(field: str, message: str) -> JSONResponse:
    return error_response(422, f"{field}: {message}", fields={field: message})


def _unavailable(detail: str) -> JSONResponse:
    return error_response(503, detail)


def _range(since: float | None, until: float | None) -> tuple[float, float] | JSONResponse:
    end = time.time() if until is None else until
    start = end - 3600.0 if since is None else since
    if start > end:
        return _invalid("query.since", f"since ({start:g}) is after until ({end:g}); both are Unix "
                        "seconds, since first")
    return max(0.0, start), end


def _history(request: Request) -> Any:
    return request.app.state.service.history


OFF = ("history is off ([history] enabled = false in the configuration); enable it and "
       "restart to record")


async def _run(request: Request, fn_name: str, *args: Any) -> Any:
    history = _history(request)
    if history is None:
        return _unavailable(OFF)
    try:
        return await asyncio.to_thread(getattr(history.reader, fn_name), *args)
    except HistoryUnavailable as exc:
        return _unavailable(str(exc))


@router.get("/api/history", response_model=HistoryPageOut, responses=_ERRORS,
            operation_id="getHistory")
async def get_history(request: Request, since: float | None = Since,
                      until: float | None = Until,
                      limit: int = Query(1000, ge=1, le=10_000,
                                         description="rows per list per page"),
                      what: Literal["both", "positions", "events"] = Query(
                          "both", description="leave out the other list")) -> Any:
    """Positions and zone events in [since, until), oldest first, a page at a time."""
    span = _range(since, until)
    if isinstance(span, JSONResponse):
        return span
    page = await _run(request, "page", span[0], span[1], limit, what)
    if isinstance(page, JSONResponse):
        return page
    return {"since": span[0], "until": span[1], "positions": page.positions,
            "events": page.events, "next_since": page.next_since}


@router.get("/api/history/heatmap", response_model=HeatmapOut, responses=_ERRORS,
            operation_id="getHistoryHeatmap")
async def get_heatmap(request: Request, since: float | None = Since,
                      until: float | None = Until,
                      cell_mm: int = Query(100, ge=10, le=1000,
                                           description="side of a floor cell, mm")) -> Any:
    """Time spent per floor cell in [since, until) (from the stored positions)."""
    span = _range(since, until)
    if isinstance(span, JSONResponse):
        return span
    cells = await _run(request, "heatmap", span[0], span[1], cell_mm)
    if isinstance(cells, JSONResponse):
        return cells
    return {"since": span[0], "until": span[1], "cell_mm": cell_mm,
            "total_s": round(sum(c.seconds for c in cells), 3),
            "cells": [{"x_mm": c.x_mm, "y_mm": c.y_mm, "seconds": c.seconds} for c in cells]}


@router.get("/api/history/occupancy", response_model=OccupancyOut, responses=_ERRORS,
            operation_id="getHistoryOccupancy")
async def get_occupancy(request: Request, since: float | None = Since,
                        until: float | None = Until) -> Any:
    """Occupied share of each zone over [since, until) and per clock hour (from events)."""
    span = _range(since, until)
    if isinstance(span, JSONResponse):
        return span
    if span[1] - span[0] > MAX_OCCUPANCY_S:
        return _invalid("query.since", f"range of {(span[1] - span[0]) / 86400:.0f} days; at most "
                        "366 days per request")
    names = {z.id: z.label for z in request.app.state.service.zones.runtime.configs}
    zones = await _run(request, "occupancy", span[0], span[1], names)
    if isinstance(zones, JSONResponse):
        return zones

    def share(busy: float, span_s: float) -> float:
        return round(busy / span_s, 4) if span_s > 0 else 0.0

    return {"since": span[0], "until": span[1], "zones": [
        {"id": z.id, "name": z.name, "occupied_s": round(z.occupied_s, 3),
         "share": share(z.occupied_s, z.span_s),
         "hours": [{"start": h, "occupied_s": round(b, 3), "share": share(b, s)}
                   for h, b, s in z.hours]}
        for z in zones]}


@router.get("/api/history/export", response_class=StreamingResponse,
            operation_id="exportHistory",
            responses={**_ERRORS, 200: {"description": "CSV with a header row",
                                        "content": {"text/csv": {"schema": {
                                            "type": "string"}}}}})
async def get_export(request: Request, since: float | None = Since,
                     until: float | None = Until,
                     what: Literal["positions", "events"] = Query(
                         "positions", description="which table")) -> Any:
    """CSV of positions or events in [since, until) (a download for spreadsheets)."""
    span = _range(since, until)
    if isinstance(span, JSONResponse):
        return span
    history = _history(request)
    if history is None:
        return _unavailable(OFF)
    try:
        await asyncio.to_thread(history.reader.check)
    except HistoryUnavailable as exc:
        return _unavailable(str(exc))
    name = time.strftime(f"tof-tracker-{what}-%Y%m%d-%H%M.csv", time.gmtime(span[0]))
    return StreamingResponse(history.reader.export_csv(span[0], span[1], what),
                             media_type="text/csv",
                             headers={"Content-Disposition": f'attachment; filename="{name}"'})
