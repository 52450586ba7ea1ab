"""The broker connection itself: building an aiomqtt client, connecting, naming failures.

Kept apart from the publisher so the aiomqtt/paho specifics (and the two gaps worked
around here) live in one place; the publisher only sees :class:`ConnectFailed` with a state
for ``/api/health`` and a sentence for the log.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import ssl
from typing import Any

import aiomqtt

from app.integrations.mqtt_settings import MqttSettings

CONNECT_TIMEOUT_S = 10.0
"""TCP connect plus CONNACK."""
DROP_GRACE_S = 0.5
"""After paho reports a drop during a connect, how long the connect may still fail on its own."""
MAX_INCOMING = 256
"""Messages received but not yet handled (HA status, commands); more are discarded."""
AUTH_REASONS = frozenset({4, 5, 134, 135})
"""CONNACK codes for bad credentials / not authorised (MQTT 3.1.1 and 5)."""

log = logging.getLogger("app.integrations.mqtt.client")


class ConnectFailed(Exception):
    """Connecting failed; ``state`` says how (auth_failed, tls_failed, unreachable)."""

    def __init__(self, state: str, message: str) -> None:
        super().__init__(message)
        self.state = state


def tls_context(settings: MqttSettings) -> ssl.SSLContext | None:
    """The TLS context for ``mqtt.tls`` (verifying the broker against ``ca_file``)."""
    if not settings.tls:
        return None
    return ssl.create_default_context(
        cafile=None if settings.ca_file is None else str(settings.ca_file))


def new_client(settings: MqttSettings, will_topic: str, will_payload: str,
               tls: ssl.SSLContext | None) -> aiomqtt.Client:
    """A client for one connection attempt; the client id is ``tof-tracker-<node_id>``."""
    s = settings
    assert s.host is not None
    return aiomqtt.Client(
        s.host, s.port, username=s.username,
        password=None if s.password is None else s.password.get_secret_value(),
        identifier=f"tof-tracker-{s.node_id}",
        will=aiomqtt.Will(will_topic, will_payload, qos=1, retain=True),
        keepalive=s.keepalive_s, timeout=CONNECT_TIMEOUT_S, tls_context=tls,
        max_queued_incoming_messages=MAX_INCOMING, logger=log)


async def connect(client: aiomqtt.Client, settings: MqttSettings) -> None:
    """Connect, or raise :class:`ConnectFailed` naming what is wrong and what to check."""
    try:
        await _enter(client)
    except BaseException as exc:
        force_close(client)
        if isinstance(exc, aiomqtt.MqttError):
            raise ConnectFailed(*describe_failure(settings, exc)) from None
        raise


async def _enter(client: aiomqtt.Client) -> None:
    """``client.__aenter__()``, failing at once when the broker drops the connection.

    aiomqtt ignores a disconnect that comes before the CONNACK (e.g. plain MQTT sent to a
    TLS listener, or a broker out of connections) and would wait for its full timeout;
    paho's own disconnect callback, chained here, says so at once.
    """
    loop = asyncio.get_running_loop()
    dropped = asyncio.Event()
    paho = client._client
    aiomqtt_callback = paho.on_disconnect

    def on_disconnect(*args: Any) -> None:
        if aiomqtt_callback is not None:
            aiomqtt_callback(*args)
        loop.call_soon_threadsafe(dropped.set)

    paho.on_disconnect = on_disconnect
    connecting = asyncio.ensure_future(client.__aenter__())
    watching = asyncio.ensure_future(dropped.wait())
    try:
        await asyncio.wait({connecting, watching}, return_when=asyncio.FIRST_COMPLETED)
        if not connecting.done():  # paho also reports a failed TCP connect as a disconnect:
            await asyncio.wait({connecting}, timeout=DROP_GRACE_S)  # let that error surface
        if connecting.done():
            connecting.result()
            return
        raise aiomqtt.MqttError("closed the connection before accepting it")
    finally:
        watching.cancel()
        if not connecting.done():
            connecting.cancel()
            with contextlib.suppress(BaseException):
                await connecting


def describe_failure(settings: MqttSettings, exc: aiomqtt.MqttError) -> tuple[str, str]:
    """(health state, log sentence) for a failed connect."""
    s = settings
    text = str(exc)
    rc = getattr(exc, "rc", None)
    code = getattr(rc, "value", rc)
    if isinstance(exc, aiomqtt.MqttCodeError) and code in AUTH_REASONS:
        if s.username is None:
            return "auth_failed", (f"the broker at {s.broker} refused the connection "
                                   f"({text}); it needs a login: set mqtt.username and "
                                   "mqtt.password")
        return "auth_failed", (f"the broker at {s.broker} refused the login of user "
                               f"{s.username!r} ({text}); check mqtt.username and "
                               "mqtt.password")
    if "SSL" in text or "certificate" in text.lower():
        return "tls_failed", (f"TLS with the broker at {s.broker} failed ({text}); check "
                              "mqtt.ca_file (the CA that signed the broker's certificate), "
                              "that mqtt.host is a name in that certificate, and that the "
                              "port is the broker's TLS listener")
    if "closed the connection" in text:
        return "unreachable", (f"the broker at {s.broker} {text}" + (
            "; is this its TLS port? then set mqtt.tls = true" if not s.tls else ""))
    if "timed out" in text:
        return "unreachable", (f"the broker at {s.broker} did not answer within "
                               f"{CONNECT_TIMEOUT_S:g} s")
    return "unreachable", f"cannot reach the broker at {s.broker} ({text})"


def lost_message(broker: str, exc: BaseException) -> str:
    """The log sentence for a connection that worked and then failed."""
    text = str(exc) or type(exc).__name__
    return f"lost the connection to the broker at {broker}: {text}"


def force_close(client: aiomqtt.Client) -> None:
    """Close the socket of a connection that failed half-way.

    aiomqtt leaves the socket of a connect that timed out (or of a hung connection it
    could not disconnect) open and watched by the event loop; paho's ``_sock_close`` is
    the one call that closes it and unregisters it from the loop.
    """
    with contextlib.suppress(Exception):
        client._client._sock_close()
