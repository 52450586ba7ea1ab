"""Optional MQTT commands (``mqtt.commands = true``): pause, background capture, estimator.

Each goes through the same control path as the REST API (``app.service.control``), so the
same validation, persistence and logging apply. Every command is answered on
``<root>/command_result``; pause and estimator also show in their state topics (published
from the snapshots, so a change made on the dashboard shows too), the background capture
in ``<root>/background`` (``running``, then ``done`` or ``failed``).

Anyone who may publish to ``<root>/command/#`` on the broker can pause the rig: the
broker's ACLs are the access control here (the HTTP token does not apply).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any, Protocol

from app.integrations.discovery import ESTIMATORS, OFF, ON, PRESS
from app.integrations.outbox import Message
from app.integrations.states import dumps
from app.integrations.topics import COMMANDS, Topics

log = logging.getLogger(__name__)


class Controls(Protocol):
    """What the commands need from the service (``app.service.control.Controller``)."""

    async def pause(self) -> None: ...

    async def resume(self) -> None: ...

    async def set_estimator(self, name: str) -> Any: ...

    async def capture_background(self) -> dict[str, Any]: ...


class CommandError(Exception):
    """A refused command; the message says what was wrong and what is accepted."""


class CommandHandler:
    """Parses one command message, runs it, and publishes the answer."""

    def __init__(self, controls: Controls, topics: Topics, send: Callable[[Message], None],
                 clock: Callable[[], float] = time.time) -> None:
        self.controls = controls
        self.topics = topics
        self._send = send
        self._clock = clock
        self._capturing = False

    def command_name(self, topic: str) -> str | None:
        """``<root>/command/pause`` -> ``pause``; None for anything else."""
        prefix = self.topics.command("")
        if not topic.startswith(prefix):
            return None
        return topic[len(prefix):]

    async def handle(self, name: str, payload: bytes) -> None:
        """Run command ``name``; never raises (a bad command is answered, not fatal)."""
        text = payload.decode("utf-8", "replace").strip()
        try:
            detail = await self._run(name, text)
        except CommandError as exc:
            log.warning("MQTT command %s %r refused: %s", name, text, exc)
            self._answer(name, text, ok=False, detail=str(exc))
            return
        except Exception as exc:  # a ControlError or a fault: answered, logged
            log.warning("MQTT command %s %r failed: %s", name, text, exc)
            self._answer(name, text, ok=False, detail=str(exc))
            return
        log.info("MQTT command %s %r: %s", name, text, detail)
        self._answer(name, text, ok=True, detail=detail)

    async def _run(self, name: str, text: str) -> str:
        if name == "pause":
            if text.upper() not in (ON, OFF):
                raise CommandError(f"payload {text!r}: send ON to pause or OFF to resume")
            if text.upper() == ON:
                await self.controls.pause()
                return "paused"
            await self.controls.resume()
            return "resumed"
        if name == "estimator":
            if text not in ESTIMATORS:
                raise CommandError(f"payload {text!r}: unknown estimator; send one of "
                                   f"{', '.join(ESTIMATORS)}")
            await self.controls.set_estimator(text)
            return f"estimator {text}"
        if name == "background":
            if text.upper() != PRESS:
                raise CommandError(f"payload {text!r}: send {PRESS} to capture the empty "
                                   "scene")
            return await self._capture()
        raise CommandError(f"unknown command {name!r}; known: {', '.join(COMMANDS)}")

    async def _capture(self) -> str:
        if self._capturing:
            raise CommandError("a background capture is already running")
        self._capturing = True
        self._background("running", "capturing the empty scene")
        try:
            result = await self.controls.capture_background()
        except Exception as exc:
            self._background("failed", str(exc))
            raise
        finally:
            self._capturing = False
        sensors = ", ".join(result.get("sensors", [])) or "no sensor"
        detail = f"background captured for {sensors} ({result.get('resolution')} zones)"
        self._background("done", detail)
        return detail

    def _background(self, state: str, detail: str) -> None:
        self._send(Message(self.topics.background, dumps(
            {"state": state, "detail": detail, "t": round(self._clock(), 3)})))

    def _answer(self, name: str, text: str, *, ok: bool, detail: str) -> None:
        self._send(Message(self.topics.command_result, dumps(
            {"command": name, "payload": text, "ok": ok, "detail": detail,
             "t": round(self._clock(), 3)}), retain=False))
