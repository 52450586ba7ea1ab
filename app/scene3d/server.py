"""The live 3D view: a viser server owned by the service, fed the latest snapshot.

The acquisition loop calls :meth:`Scene3D.publish` (O(1): it stores the snapshot and wakes
a publisher thread). The publisher renders at most ``scene3d_max_hz`` from whatever is
newest, one ``server.atomic()`` batch per update, assigning properties of nodes created
once, so a slow 3D client never slows acquisition or grows memory (viser coalesces unsent
updates per node). While no browser has the view open it draws nothing (the dashboard
unloads a hidden 3D view, so a closed tab costs the Pi no CPU). Panel controls that change
the service go through the controller, on the service's own asyncio loop: the same
functions the REST API calls.

viser is imported lazily in :meth:`Scene3D.start` so that ``--no-3d`` and a 32-bit Pi can
run the service without it.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import platform
import socket
import threading
import time
import typing
from collections.abc import Callable, Coroutine
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from app.config import Settings
from app.service.snapshot import Snapshot
from tracking.geometry import Rig

if TYPE_CHECKING:
    import viser

    from app.scene3d.build import SceneNodes, ViewOptions

log = logging.getLogger(__name__)

UNSUPPORTED_MACHINES = frozenset({"armv7l", "armv6l"})
"""32-bit ARM: viser's compiled dependencies have no wheels there (64-bit Pi OS has them)."""

ESTIMATORS: tuple[str, ...] = typing.get_args(Settings.model_fields["estimator"].annotation)
TRAIL_POINTS_MAX = 500
AUTH_NOTE = ("**Controls are off:** this service requires a write token and viser has no "
             "authentication, so changes are made from the dashboard or the REST API "
             "with the token. The view stays live.")
NO_CONTROLLER_NOTE = "**View only:** this service offers no controls here."


class Scene3DError(RuntimeError):
    """The 3D view cannot start: the message says why and what to do."""


class SceneController(Protocol):
    """What the 3D panel needs from the service (``app/service/control.py`` provides it)."""

    @property
    def loop(self) -> asyncio.AbstractEventLoop | None:
        """The service's event loop (None before the service started)."""

    @property
    def auth_required(self) -> bool:
        """True when a write token is configured: the panel then offers no controls."""

    async def set_estimator(self, name: str) -> object: ...

    async def set_paused(self, paused: bool) -> object: ...

    async def capture_background(self) -> object: ...


def check_platform(machine: str | None = None) -> None:
    """Refuse 32-bit ARM with the fix, instead of an obscure import or build error."""
    arch = (machine if machine is not None else platform.machine()).lower()
    if arch in UNSUPPORTED_MACHINES:
        raise Scene3DError(
            f"the 3D view (viser) is not supported on 32-bit ARM ({arch}): its compiled "
            "dependencies (numpy, msgspec, zstandard) ship wheels for 64-bit Raspberry Pi OS "
            "only; install 64-bit Pi OS, or run with --no-3d"
        )


def check_port_free(host: str, port: int) -> None:
    """Fail before viser would silently hop to the next port."""
    if port == 0:
        return
    try:
        infos = socket.getaddrinfo(host or None, port, type=socket.SOCK_STREAM,
                                   flags=socket.AI_PASSIVE)
    except socket.gaierror as exc:
        raise Scene3DError(f"viser host {host!r}: cannot resolve ({exc.strerror}); "
                           "set host to an address of this machine") from None
    family, socktype, proto, _, addr = infos[0]
    with socket.socket(family, socktype, proto) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(addr)
        except OSError as exc:
            raise port_taken_error(host, port, exc.strerror) from None


def port_taken_error(host: str, port: int, why: str | None = None) -> Scene3DError:
    """The one wording for a busy viser port."""
    reason = f" ({why})" if why else ""
    return Scene3DError(
        f"viser port {port} on {host} is already in use{reason}; stop the other program "
        "(or tof-tracker instance) using it, choose another with --viser-port, "
        "or run with --no-3d"
    )


def check_client_bundled(viser_dir: Path) -> None:
    """The browser client must come from the installed package: a wheel ships it prebuilt.
    A source checkout of viser would instead try to build it with npm (network)."""
    index = viser_dir / "client" / "build" / "index.html"
    from_source = viser_dir.name == "viser" and viser_dir.parent.name == "src"
    if from_source or not index.is_file():
        raise Scene3DError(
            f"the viser client bundle is not installed ({index} missing, or viser is a source "
            "checkout that would build it with npm); install viser from its wheel "
            "(pip install --force-reinstall viser) or run with --no-3d"
        )


def _viser_prints_to_stderr() -> None:
    """viser prints its banner and notices with rich to stdout, which would corrupt
    ``bench --json`` and any piped output; send rich's global console to stderr instead
    (nothing else in tof-tracker uses rich)."""
    import rich

    if not rich.get_console().stderr:
        rich.reconfigure(stderr=True)


class Scene3D:
    """The viser server, its scene and panel, and the publisher thread feeding them."""

    def __init__(self, settings: Settings, rig: Rig, controller: SceneController | None, *,
                 host: str | None = None, port: int | None = None,
                 max_hz: float | None = None, offline_ok: bool = True,
                 draw_without_viewers: bool = False) -> None:
        self.settings = settings
        self.host = host if host is not None else settings.host
        self.requested_port = port if port is not None else settings.viser_port
        self.max_hz = float(max_hz if max_hz is not None else settings.scene3d_max_hz)
        if not 0 < self.max_hz <= 240:
            raise ValueError(f"max_hz = {self.max_hz}: must be in (0, 240]")
        self.offline_ok = offline_ok
        self.draw_without_viewers = draw_without_viewers
        """False (the service): no browser connected, no drawing. True: draw anyway, for
        tests that read the nodes with no browser attached."""
        """True: serve only the packaged, prebuilt client (no build step, no internet)."""
        self._controller = controller
        self._rig = rig
        self._pending_rig: Rig | None = None
        self._latest: Snapshot | None = None
        self._server: viser.ViserServer | None = None
        self._nodes: SceneNodes | None = None
        self._view: ViewOptions | None = None
        self._gui: dict[str, Any] = {}
        self._synced: dict[str, object] = {}
        self._wake = threading.Event()
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._view_dirty = False
        self.published = 0
        self.rendered = 0
        self.skipped = 0
        """Snapshots not drawn because no browser had the 3D view open."""
        self.render_errors = 0
        self.last_action_error: str | None = None

    # ------------------------------------------------------------------ lifecycle
    @property
    def port(self) -> int:
        """The port viser really listens on (after :meth:`start`)."""
        if self._server is None:
            raise RuntimeError("Scene3D is not started")
        return int(self._server.get_port())

    @property
    def running(self) -> bool:
        return self._server is not None

    @property
    def server(self) -> viser.ViserServer:
        """The viser server (for tests and the service's health report)."""
        if self._server is None:
            raise RuntimeError("Scene3D is not started")
        return self._server

    @property
    def nodes(self) -> SceneNodes:
        if self._nodes is None:
            raise RuntimeError("Scene3D is not started")
        return self._nodes

    def start(self) -> None:
        """Bind the viser port, build the scene and panel, start the publisher."""
        if self._server is not None:
            raise RuntimeError("Scene3D already started")
        check_platform()
        try:
            import viser
        except ImportError as exc:
            raise Scene3DError(f"the 3D view needs the viser package ({exc}); install it "
                               "(pip install viser) or run with --no-3d") from None
        from app.scene3d.build import ViewOptions

        if self.offline_ok:
            check_client_bundled(Path(viser.__file__).resolve().parent)
        check_port_free(self.host, self.requested_port)
        _viser_prints_to_stderr()
        server = viser.ViserServer(host=self.host, port=self.requested_port,
                                   label="tof-tracker 3D", verbose=False)
        if self.requested_port != 0 and server.get_port() != self.requested_port:
            got = server.get_port()
            server.stop()
            raise port_taken_error(self.host, self.requested_port,
                                   f"viser would have moved to {got}")
        self._server = server
        self._view = ViewOptions()
        self._synced = {}
        try:
            self._build_scene(self._rig)
            self._build_gui()
        except Exception:
            self._server = None
            server.stop()
            raise
        self._stopping.clear()
        self._thread = threading.Thread(target=self._run, name="scene3d-publisher",
                                        daemon=True)
        self._thread.start()
        log.info("3D view on http://%s:%d/", self.host, server.get_port())

    def stop(self) -> None:
        """Stop the publisher, then viser: no threads left, port freed. Idempotent."""
        self._stopping.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        server, self._server = self._server, None
        self._nodes = None
        self._gui = {}
        if server is not None:
            server.stop()

    def publish(self, snapshot: Snapshot) -> None:
        """Hand over the newest snapshot; never blocks, only the latest is drawn."""
        self._latest = snapshot
        self.published += 1
        self._wake.set()

    def set_rig(self, rig: Rig) -> None:
        """New poses or resolution: the publisher rebuilds the sensor nodes once."""
        self._pending_rig = rig
        self._wake.set()

    def status(self) -> dict[str, object]:
        """Figures for health and the dashboard."""
        running = self._server is not None
        return {
            "running": running,
            "port": self.port if running else None,
            "clients": len(self.server.get_clients()) if running else 0,
            "published": self.published,
            "rendered": self.rendered,
            "skipped": self.skipped,
            "render_errors": self.render_errors,
            "max_hz": self.max_hz,
        }

    # ------------------------------------------------------------------ scene
    def _build_scene(self, rig: Rig) -> None:
        from app.scene3d.build import MM_TO_M, build_nodes, frame_centre_mm

        server = self.server
        assert self._view is not None
        if self._nodes is not None:
            self._nodes.remove()
        self._nodes = build_nodes(server, rig, rays_visible=self._view.rays_visible)
        self._rig = rig
        cx, cy = frame_centre_mm(rig)
        server.initial_camera.look_at = (cx * MM_TO_M, cy * MM_TO_M, -0.15)
        server.initial_camera.position = (cx * MM_TO_M, cy * MM_TO_M - 1.35, 1.0)
        server.initial_camera.up = (0.0, 0.0, 1.0)

    def _run(self) -> None:
        """Publisher thread: wait for news, draw the newest, then rest out the rate limit."""
        period_s = 1.0 / self.max_hz
        drawn: Snapshot | None = None
        while not self._stopping.is_set():
            self._wake.wait()
            self._wake.clear()
            if self._stopping.is_set():
                break
            snapshot = self._latest
            rig = self._pending_rig
            if rig is None and snapshot is not None and snapshot.rig != self._rig:
                rig = snapshot.rig
            if snapshot is None or (snapshot is drawn and rig is None
                                    and not self._view_dirty):
                continue
            if not self._has_viewers():
                # Nobody looks (the dashboard unloads a hidden 3D view): no work, no
                # messages. A viewer that connects gets the scene as last drawn and the
                # next snapshot within a frame period.
                self.skipped += 1
                self._stopping.wait(period_s)
                continue
            started = time.monotonic()
            try:
                self._render_once(snapshot, rig)
                drawn = snapshot
            except Exception:
                self.render_errors += 1
                if self.render_errors == 1 or self.render_errors % 1000 == 0:
                    log.exception("3D scene update failed (%d so far)", self.render_errors)
            self._stopping.wait(max(0.0, period_s - (time.monotonic() - started)))

    def _has_viewers(self) -> bool:
        server = self._server
        if self.draw_without_viewers:
            return True
        return server is not None and bool(server.get_clients())

    def _render_once(self, snapshot: Snapshot, rig: Rig | None) -> None:
        from app.scene3d.build import render

        if rig is not None:
            if rig is self._pending_rig:  # a newer set_rig() keeps its place in the queue
                self._pending_rig = None
            self._build_scene(rig)
        self._view_dirty = False
        assert self._nodes is not None and self._view is not None
        render(self.server, self._nodes, snapshot, self._view)
        self._sync_gui(snapshot)
        self.rendered += 1

    # ------------------------------------------------------------------ panel
    def _controls_allowed(self) -> bool:
        return self._controller is not None and not self._controller.auth_required

    def _build_gui(self) -> None:
        from app.scene3d.build import ViewOptions

        gui = self.server.gui
        view = self._view or ViewOptions()
        self._gui["status"] = gui.add_markdown("Waiting for the first frame…")
        if self._controls_allowed():
            with gui.add_folder("Tracking"):
                est = gui.add_dropdown("Estimator", ESTIMATORS,
                                       initial_value=self.settings.estimator)
                pause = gui.add_checkbox("Pause", False)
                capture = gui.add_button("Capture background",
                                         hint="Learn the empty scene (no target in the frame)")
            est.on_update(self._on_estimator)
            pause.on_update(self._on_pause)
            capture.on_click(self._on_capture)
            self._gui.update(estimator=est, pause=pause, capture=capture)
        else:
            note = AUTH_NOTE if self._controller is not None else NO_CONTROLLER_NOTE
            self._gui["note"] = gui.add_markdown(note)
        with gui.add_folder("View"):
            trail = gui.add_slider("Trail length", min=0, max=TRAIL_POINTS_MAX, step=10,
                                   initial_value=view.trail_points)
            rays = gui.add_checkbox("Show rays", view.rays_visible)
        trail.on_update(self._on_trail)
        rays.on_update(self._on_rays)
        self._gui.update(trail=trail, rays=rays)

    def _sync_gui(self, snapshot: Snapshot) -> None:
        """Show the service's state in the panel, edge-triggered: only a change of the
        service's value overwrites the widget, so a click is never undone by a snapshot
        taken just before the service applied it."""
        result = snapshot.result
        values: dict[str, object] = {"pause": snapshot.paused}
        configured = snapshot.meta.get("estimator", result.estimator)
        if configured in ESTIMATORS:
            values["estimator"] = configured
        for key, value in values.items():
            handle = self._gui.get(key)
            if handle is not None and self._synced.get(key) != value:
                self._synced[key] = value
                handle.value = value  # a programmatic event: client is None, ignored below
        lines = []
        if result.valid and result.x_mm is not None and result.y_mm is not None:
            from app.scene3d.build import target_text

            lines.append(f"**Target** {target_text(snapshot)}")
        else:
            lines.append("**No target**")
        lines.append(f"estimator `{result.estimator}` · {snapshot.mode}"
                     + (" · **paused**" if snapshot.paused else ""))
        if self.last_action_error:
            lines.append(f"last action failed: {self.last_action_error}")
        self._gui["status"].content = "  \n".join(lines)

    def _submit(self, action: str, make_coro: Callable[[], Coroutine[Any, Any, object]]) -> None:
        """Run a controller coroutine on the service's loop; never wait for it."""
        controller = self._controller
        if controller is None or controller.auth_required:
            return
        loop = controller.loop
        if loop is None:
            log.warning("3D panel: %s dropped: the service is not running", action)
            return
        coro = make_coro()
        try:
            future = asyncio.run_coroutine_threadsafe(coro, loop)
        except RuntimeError as exc:  # the service's loop is closed (shutting down)
            coro.close()
            log.warning("3D panel: %s dropped: %s", action, exc)
            return
        future.add_done_callback(lambda f: self._action_done(action, f))

    def _action_done(self, action: str, future: concurrent.futures.Future[object]) -> None:
        if future.cancelled():
            return
        exc = future.exception()
        self.last_action_error = None if exc is None else f"{action}: {exc}"
        if exc is not None:
            log.warning("3D panel: %s failed: %s", action, exc)

    @staticmethod
    def _from_client(event: Any) -> bool:
        """True for a viewer's action; our own ``handle.value = ...`` has no client."""
        return getattr(event, "client", None) is not None

    def _on_estimator(self, event: Any) -> None:
        if self._from_client(event) and self._controller is not None:
            name = str(event.target.value)
            ctl = self._controller
            self._submit(f"estimator {name}", lambda: ctl.set_estimator(name))

    def _on_pause(self, event: Any) -> None:
        if self._from_client(event) and self._controller is not None:
            paused = bool(event.target.value)
            ctl = self._controller
            self._submit("pause" if paused else "resume", lambda: ctl.set_paused(paused))

    def _on_capture(self, event: Any) -> None:
        if self._from_client(event) and self._controller is not None:
            ctl = self._controller
            self._submit("capture background", ctl.capture_background)

    def _on_trail(self, event: Any) -> None:
        if self._view is not None:
            self._view.trail_points = int(event.target.value)
            self._view_dirty = True
            self._wake.set()

    def _on_rays(self, event: Any) -> None:
        if self._view is not None:
            self._view.rays_visible = bool(event.target.value)
            self._view_dirty = True
            self._wake.set()
