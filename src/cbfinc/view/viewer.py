"""The interactive 3-D viewer: a :mod:`viser` server showing one :class:`Recording`.

viser serves its own browser client from the installed package (nothing is fetched from the
network). The scene: the robot's visual meshes (:mod:`cbfinc.view.meshes`) on one frame per
link, the boxes (moving ones moving), the floor grid, the tool-tip trace, the search tree as
tool-tip segments and node points (toggled in the panel), start and goal markers. The panel:
play/pause, a time slider, the playback speed, and the read-outs at the current time: clearance
[mm], and where the method has them h and |u − u_nom| [rad/s] ("–" where it has none).

:class:`PlanViewer` runs the playback in a thread of its own at :data:`STREAM_HZ`; the caller
keeps the process alive (``cbfinc view`` waits for Ctrl-C) and calls :meth:`PlanViewer.close`.
"""

from __future__ import annotations

import errno
import math
import threading
import time
from typing import Any

import numpy as np

from cbfinc.errors import InvalidInputError
from cbfinc.robots.robot import Robot
from cbfinc.robots.robot_profile import DEFAULTS, profile_of
from cbfinc.view.meshes import LinkMesh, visual_meshes
from cbfinc.view.recording import Recording
from cbfinc.view.replay import tool_tip, tree_segments

#: Rate at which a playing viewer sends poses to the browser [Hz].
STREAM_HZ = 30.0


#: Longest wait for the name of ``--host`` to resolve [s]: an unreachable name server must not
#: hang the viewer.
RESOLVE_TIMEOUT = 5.0


def _resolve(host: str, port: int) -> list[tuple]:
    """``socket.getaddrinfo`` of a listening address, given up after :data:`RESOLVE_TIMEOUT`."""
    import socket

    found: list = []

    def lookup() -> None:
        try:
            found.append(socket.getaddrinfo(host, port, type=socket.SOCK_STREAM,
                                            flags=socket.AI_PASSIVE))
        except (OSError, UnicodeError) as exc:  # gaierror, or a label IDNA refuses
            found.append(exc)

    worker = threading.Thread(target=lookup, name="cbfinc-resolve", daemon=True)
    worker.start()
    worker.join(RESOLVE_TIMEOUT)
    if not found:
        raise InvalidInputError(f"--host: {host!r} did not resolve within "
                                f"{RESOLVE_TIMEOUT:g} s")
    if isinstance(found[0], BaseException):
        raise InvalidInputError(f"--host: cannot resolve {host!r} ({found[0]})")
    return found[0]


def check_address(host: Any, port: Any) -> None:
    """Refuse an address the server could not listen on, before any thread is started.

    viser binds in a thread of its own: a port out of range kills that thread and leaves the
    caller waiting for ever, a host that is not this machine's makes it try 1000 ports in turn,
    and a port in use silently moves it to the next one. So the address is tried here first: it
    must resolve (an empty host would mean every interface and is refused), and each of its
    addresses must be free to bind on this machine.

    Raises:
        InvalidInputError: ``--host: ...`` or ``--port: ...`` on one line.
    """
    import socket

    if not isinstance(host, str) or not host.strip() or "\x00" in host or len(host) > 253:
        raise InvalidInputError(f"--host: must be an address or a host name of this machine "
                                f"(an empty one would listen on every interface), got {host!r}")
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise InvalidInputError(f"--port: must be an integer in [0, 65535], got {port!r}")
    for family, kind, proto, _, addr in _resolve(host, port):
        with socket.socket(family, kind, proto) as sock:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio binds
            try:
                sock.bind(addr)
            except OSError as exc:
                what = "--port" if exc.errno == errno.EADDRINUSE else "--host"
                raise InvalidInputError(f"{what}: cannot listen on {addr[0]} port {port} "
                                        f"({exc.strerror or exc})") from None


def start_server(host: str = "127.0.0.1", port: int = 8080):
    """A running, empty ``viser.ViserServer`` (port 0: a free one); the address is checked
    first (:func:`check_address`)."""
    check_address(host, port)
    import viser

    return viser.ViserServer(host=host, port=port, verbose=False)


def server_url(server) -> str:
    """The page of a running server."""
    host = server.get_host()
    host = "localhost" if host in ("0.0.0.0", "127.0.0.1", "::", "localhost") else host
    return f"http://{host}:{server.get_port()}"


def _wxyz(R: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (w, x, y, z) of a (3, 3) rotation."""
    import pinocchio as pin

    q = pin.Quaternion(np.asarray(R, dtype=float))  # coeffs (x, y, z, w)
    x, y, z, w = q.coeffs()
    return np.array([w, x, y, z])


def _rgb(color: np.ndarray) -> tuple[int, int, int]:
    return tuple(int(round(255 * float(np.clip(c, 0, 1)))) for c in color[:3])  # type: ignore


def _fmt(x: float, scale: float, digits: int, unit: str = "") -> str:
    return "–" if not math.isfinite(x) else f"{x * scale:.{digits}f}{unit}"


class PlanViewer:
    """A running viser server that shows ``rec`` of ``robot`` in ``scene``.

    Args:
        robot: the robot of the recording.
        scene: the :class:`~cbfinc.scene.Scene` (boxes drawn at the frame's time).
        rec: what to show.
        host, port: where the server listens (port 0: a free one; see :attr:`port`).
        meshes: the robot's visual meshes (default: :func:`visual_meshes`).
        autoplay: start playing at once.
        server: a running ``viser.ViserServer`` to fill (``host`` and ``port`` are then
            ignored): ``cbfinc view`` starts it first, so that the browser loads the client
            while the recording is read.
    """

    def __init__(self, robot: Robot, scene, rec: Recording, *, host: str = "127.0.0.1",
                 port: int = 8080, meshes: list[LinkMesh] | None = None,
                 autoplay: bool = True, server=None) -> None:

        self.robot, self.scene, self.rec = robot, scene, rec
        self.meshes = visual_meshes(robot) if meshes is None else meshes
        self.frames = list(dict.fromkeys(m.frame for m in self.meshes))
        # the read-outs of every frame, formatted once
        self._text = [(_fmt(float(c), 1000, 1), _fmt(float(h), 1, 4), _fmt(float(u), 1, 4))
                      for c, h, u in zip(rec.clearance, rec.h, rec.correction, strict=True)]
        self._data = robot.model.createData()
        self._frame_ids = [robot.model.getFrameId(name) for name in self.frames]
        self._t0 = float(rec.times[0])
        self.duration = rec.duration
        self.server = start_server(host, port) if server is None else server
        self.port = int(self.server.get_port())
        self.host = host if server is None else self.server.get_host()
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._playing = autoplay and len(rec.times) > 1
        self._t = 0.0
        self._frame = -1
        self._stop = threading.Event()
        self.frames_sent = 0
        self._build_scene()
        self._build_gui()
        self._show(0.0)
        self._thread = threading.Thread(target=self._run, name="cbfinc-viewer", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        """The page to open."""
        return server_url(self.server)

    # ------------------------------------------------------------------ scene
    def _build_scene(self) -> None:
        sc, rec = self.server.scene, self.rec
        sc.set_up_direction("+z")
        # no environment map and no shadows: with software WebGL (a machine without a GPU,
        # headless Chromium) the environment map alone takes the page from ~55 frames/s to ~1
        # (benchmarks/bench_viewer.py); the default lights shade the meshes well enough
        sc.configure_environment_map(None)
        sc.configure_default_lights(cast_shadow=False)
        profile = profile_of(self.robot)
        target = DEFAULTS["live_target"] if profile is None else profile.live_target
        self.server.initial_camera.look_at = target
        self.server.initial_camera.position = (1.5, 1.25, 1.25)
        sc.add_grid("/floor", width=2.0, height=2.0, cell_size=0.1, plane="xy",
                    position=(0.0, 0.0, 0.0))
        self._link = {}
        for name in self.frames:
            self._link[name] = sc.add_frame(f"/robot/{name}", show_axes=False)
        for i, m in enumerate(self.meshes):
            P = m.placement
            sc.add_mesh_simple(f"/robot/{m.frame}/visual_{i}", vertices=m.vertices,
                               faces=m.faces, color=_rgb(m.color), position=tuple(P[:3, 3]),
                               wxyz=tuple(_wxyz(P[:3, :3])), cast_shadow=False,
                               receive_shadow=False)
        self._boxes = []
        for k, b in enumerate(self.scene.boxes):
            self._boxes.append(sc.add_box(
                f"/boxes/{k}", dimensions=tuple(2 * b.half_extents), color=(217, 89, 64),
                opacity=0.45, wxyz=tuple(b.quat_wxyz), position=tuple(b.center),
                cast_shadow=False, receive_shadow=False))
        self._shapes = []
        for j, s in enumerate(self.scene.shapes):  # cylinders, spheres, capsules: their meshes
            v, f = s.local_mesh(32)
            self._shapes.append(sc.add_mesh_simple(
                f"/shapes/{j}", vertices=v.astype(np.float32), faces=f.astype(np.uint32),
                color=(217, 89, 64), opacity=0.45, wxyz=tuple(s.quat_wxyz),
                position=tuple(s.center), cast_shadow=False, receive_shadow=False))
        tips = tool_tip(self.robot, rec.states)
        if len(tips) > 1:
            seg = np.stack([tips[:-1], tips[1:]], axis=1)
            self._trace = sc.add_line_segments("/trace", points=seg, colors=(26, 89, 217),
                                               thickness=2.0, thickness_units="screen")
        self._tip = sc.add_icosphere("/tip", radius=0.012, color=(26, 89, 217),
                                     position=tuple(tips[0]))
        tree = tree_segments(self.robot, rec)
        self._tree = []
        if len(tree):
            self._tree.append(sc.add_line_segments("/tree/edges", points=tree,
                                                   colors=(51, 166, 77), thickness=1.0,
                                                   thickness_units="screen"))
            nodes = tool_tip(self.robot, rec.tree_states)
            self._tree.append(sc.add_point_cloud("/tree/nodes", points=nodes.astype(np.float32),
                                                 colors=(51, 166, 77), point_size=0.008))
            for h in self._tree:
                h.visible = False

    # ------------------------------------------------------------------ panel
    def _build_gui(self) -> None:
        gui, rec = self.server.gui, self.rec
        gui.add_markdown(f"**{rec.title}**")
        self._play = gui.add_button("Pause" if self._playing else "Play")
        self._slider = gui.add_slider("time [s]", min=0.0, max=max(self.duration, 1e-3),
                                      step=1 / STREAM_HZ / 2, initial_value=0.0)
        self._speed = gui.add_slider("speed", min=0.1, max=4.0, step=0.1, initial_value=1.0)
        self._clear = gui.add_text("clearance [mm]", initial_value="–", disabled=True)
        self._h = gui.add_text("h", initial_value="–", disabled=True)
        self._corr = gui.add_text("|u − u_nom| [rad/s]", initial_value="–", disabled=True)
        self._show_tree = gui.add_checkbox("search tree", initial_value=False,
                                           disabled=not self._tree)
        self._show_trace = gui.add_checkbox("tool-tip trace", initial_value=True)

        @self._play.on_click
        def _(_event) -> None:
            with self._lock:
                self._playing = not self._playing
                if self._playing and self._t >= self.duration:
                    self._t = 0.0
            self._play.label = "Pause" if self._playing else "Play"

        @self._slider.on_update
        def _(event) -> None:
            if self._setting_slider or event.client is None:  # our own playback's update
                return
            with self._lock:
                self._playing = False
                self._t = float(self._slider.value)
            self._play.label = "Play"
            self._show(self._t)

        @self._show_tree.on_update
        def _(_event) -> None:
            for h in self._tree:
                h.visible = bool(self._show_tree.value)

        @self._show_trace.on_update
        def _(_event) -> None:
            if hasattr(self, "_trace"):
                self._trace.visible = bool(self._show_trace.value)

    _setting_slider = False

    # ------------------------------------------------------------------ playback
    def frame_at(self, t: float) -> int:
        """Index of the last frame at or before ``t`` [s from the start]."""
        i = int(np.searchsorted(self.rec.times, self._t0 + t, side="right")) - 1
        return min(max(i, 0), len(self.rec.times) - 1)

    def state_at(self, t: float) -> np.ndarray:
        """(n,) configuration at ``t`` [s from the start]: linear between the frames, i.e. on
        the planned piecewise-linear path (the frames hold its corners)."""
        times, states = self.rec.times, self.rec.states
        i = self.frame_at(t)
        if i + 1 >= len(times) or times[i + 1] <= times[i]:
            return states[i]
        a = min(max((self._t0 + t - times[i]) / (times[i + 1] - times[i]), 0.0), 1.0)
        return states[i] + a * (states[i + 1] - states[i])

    def _show(self, t: float) -> None:
        """Send the arm at time ``t`` [s from the start] (interpolated, so every tick of the
        playback is a new pose), the boxes, and the read-outs of the frame at or before it."""
        import pinocchio as pin

        k = self.frame_at(t)
        q = self.state_at(t)
        model, data = self.robot.model, self._data
        # one sender at a time (the playback thread, and set_time or the slider from others):
        # the kinematics data are shared
        with self._send_lock, self.server.atomic():
            pin.forwardKinematics(model, data, q)
            for name, fid in zip(self.frames, self._frame_ids, strict=True):
                H = pin.updateFramePlacement(model, data, fid)
                handle = self._link[name]
                handle.position = np.array(H.translation)
                handle.wxyz = _wxyz(H.rotation)
            self._tip.position = tool_tip(self.robot, q[None])[0]
            time_t = self._t0 + t
            for box, handle in zip(self.scene.obstacles, self._boxes + self._shapes,
                                   strict=True):
                if box.is_moving:
                    handle.position = tuple(box.center + box.velocity * time_t)
            if k != self._frame:
                self._clear.value, self._h.value, self._corr.value = self._text[k]
                self._frame = k
            self.frames_sent += 1
            self._setting_slider = True
            try:
                self._slider.value = round(t, 4)
            finally:
                self._setting_slider = False

    def set_time(self, t: float) -> None:
        """Pause and show time ``t`` [s from the start]."""
        with self._lock:
            self._playing = False
            self._t = min(max(float(t), 0.0), self.duration)
        self._show(self._t)

    def play(self) -> None:
        """Play from the current time (from the start when at the end)."""
        with self._lock:
            if self._t >= self.duration:
                self._t = 0.0
            self._playing = True

    def _run(self) -> None:
        period = 1.0 / STREAM_HZ
        last = next_tick = time.perf_counter()
        while not self._stop.is_set():
            now = time.perf_counter()
            dt, last = now - last, now
            with self._lock:
                playing = self._playing
                if playing:
                    self._t += dt * float(self._speed.value)
                    if self._t > self.duration:
                        self._t = 0.0  # loop
                t = self._t
            if playing:
                self._show(t)
            # fixed deadlines (not a fixed sleep), so that the time a frame takes to send does
            # not lower the rate: a tick late by less than a period is made up by the next one;
            # more than a period behind (an overloaded machine), the schedule starts again
            next_tick += period
            if next_tick < time.perf_counter() - period:
                next_tick = time.perf_counter()
            self._stop.wait(max(0.0, next_tick - time.perf_counter()))

    def close(self) -> None:
        """Stop the playback thread and the server."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.server.stop()
