"""The live viewer (``rawfield view RUN``): a web page (viser, the library nerfstudio's viewer is built on)
that renders a trained field as the camera orbits or flies, with the look as sliders — EV, focus (and
click-to-focus on a pixel, from the rendered depth), aperture, white balance, tone curve or OCIO view — the
same :func:`rawfield.workflows.radiance.to_display` that ``rawfield render`` writes with, so what you see is
what ``render`` writes. Progressive: a coarse image (¼ of the size) while the camera moves, refined when it
stops, the render time shown. Buttons save the current view (PNG, EXR into ``RUN/renders/viewer/``) and add
a keyframe to ``RUN/paths/viewer.json`` (:mod:`rawfield.radiance.keyframes`; ``rawfield render RUN --path
RUN/paths/viewer.json`` renders the path).

The browser camera is viser's OpenCV camera-to-world (``P_world = R p_cam + t``), the run's own normalised
world; its vertical field of view and the canvas's aspect give square-pixel intrinsics. Bound to 127.0.0.1
unless ``host`` says otherwise.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

COARSE = 0.25
"""Scale of the image rendered while the camera moves."""
SETTLE_S = 0.3
"""Seconds without a camera change before the full-size render."""


def browser_camera(position, wxyz, fov: float, width: int, height: int):
    """A render :class:`~rawfield.radiance.cameras.Camera` from viser's camera state (vertical ``fov`` in
    radians, square pixels, centred principal point)."""
    from scipy.spatial.transform import Rotation

    from rawfield.radiance.cameras import Camera

    w, x, y, z = (float(v) for v in wxyz)
    rot = Rotation.from_quat([x, y, z, w]).as_matrix()
    f = 0.5 * height / math.tan(0.5 * fov)
    c2w = np.concatenate([rot, np.asarray(position, dtype=np.float64).reshape(3, 1)], 1)
    return Camera(int(width), int(height), f, f, width / 2, height / 2, c2w)


@dataclass
class _ClientState:
    changed: float = field(default_factory=time.time)
    version: int = 1
    done: tuple[int, float] = (0, 0.0)  # (version, scale) of the last image sent
    last: dict | None = None  # the last full-size render: camera, linear rgb, depth


class Viewer:
    """A running viewer of ``run_dir`` (module doc); :meth:`stop` ends it."""

    def __init__(self, run_dir: str | Path, *, host: str = "127.0.0.1", port: int = 8080,
                 device: str | None = None, max_size: int | None = None) -> None:
        import viser

        from rawfield.isp.config import TONEMAPS
        from rawfield.isp.display import list_views
        from rawfield.workflows.radiance import Run, load_model

        self.run = Run(run_dir)
        self.model, self.cams, self.info = load_model(self.run, device)
        self.max_size = max_size or max(self.cams[0].width, self.cams[0].height)
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.port = self.server.get_port()
        self._lock = threading.Lock()  # one render at a time (the model is shared)
        self._clients: dict[int, _ClientState] = {}
        self._stop = threading.Event()
        g = self.server.gui
        near, far = float(self.info.get("near") or 0.05), float(self.info.get("far") or 10.0)
        with g.add_folder("Look"):
            self.ev = g.add_slider("EV", min=-5.0, max=5.0, step=0.1, initial_value=0.0)
            self.as_shot = g.add_checkbox("As-shot white balance", initial_value=True)
            self.kelvin = g.add_slider("White balance (K)", min=2000, max=12000, step=100, initial_value=5500)
            self.tonemap = g.add_dropdown("Tone curve", options=["auto", *[t for t in TONEMAPS if t != "none"], "none"],
                                          initial_value="auto")
            self.view = g.add_dropdown("OCIO view", options=["(tone curve)", *list_views()],
                                       initial_value="(tone curve)")
        with g.add_folder("Lens"):
            self.aperture = g.add_slider("Aperture radius", min=0.0, max=0.05 * far, step=0.0005 * far,
                                         initial_value=0.0)
            self.focus = g.add_slider("Focus distance", min=near, max=far, step=(far - near) / 500,
                                      initial_value=0.5 * (near + far))
            g.add_markdown("Click the view to focus there.")
        with g.add_folder("Save"):
            self.save_png = g.add_button("Save PNG")
            self.save_exr = g.add_button("Save EXR")
            self.add_key = g.add_button("Add keyframe")
        self.status = g.add_markdown("render: –")
        for h in (self.ev, self.as_shot, self.kelvin, self.tonemap, self.view, self.aperture, self.focus):
            h.on_update(lambda _: self._touch_all())
        self.save_png.on_click(lambda ev: self._save(ev.client, "png"))
        self.save_exr.on_click(lambda ev: self._save(ev.client, "exr"))
        self.add_key.on_click(lambda ev: self._add_keyframe(ev.client))
        self.server.scene.on_click()(self._click)
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(lambda c: self._clients.pop(c.client_id, None))
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    # -- state ---------------------------------------------------------------------------------------
    def look(self) -> dict:
        """The GUI's look: EV, white balance (kelvin or None), tone curve, OCIO view (or None)."""
        return {"ev": float(self.ev.value), "white_balance": None if self.as_shot.value else float(self.kelvin.value),
                "tonemap": self.tonemap.value, "view": None if self.view.value == "(tone curve)" else self.view.value}

    def _touch_all(self) -> None:
        for st in self._clients.values():
            st.version += 1

    def _connect(self, client) -> None:
        from scipy.spatial.transform import Rotation

        c = self.cams[0]
        x, y, z, w = Rotation.from_matrix(c.c2w[:, :3]).as_quat()
        client.camera.position = c.c2w[:, 3]
        client.camera.wxyz = (w, x, y, z)
        client.camera.fov = 2 * math.atan(0.5 * c.height / c.fy)
        st = _ClientState()
        self._clients[client.client_id] = st

        def moved(_) -> None:
            st.changed = time.time()
            st.version += 1

        client.camera.on_update(moved)

    def camera_for(self, client, scale: float = 1.0):
        """The render camera of ``client``'s view at ``scale`` of the full size (the canvas's aspect, the
        longer side at most ``max_size``)."""
        cam = client.camera
        w, h = max(int(cam.image_width), 1), max(int(cam.image_height), 1)
        s = min(1.0, self.max_size / max(w, h)) * scale
        return browser_camera(cam.position, cam.wxyz, cam.fov, max(1, round(w * s)), max(1, round(h * s)))

    # -- rendering -----------------------------------------------------------------------------------
    def render(self, cam) -> dict:
        """Render ``cam`` with the GUI's lens → ``{"rgb" (raw space), "depth", "camera", "seconds"}``."""
        from rawfield.radiance.views import render_view

        t0 = time.perf_counter()
        radius = float(self.aperture.value)
        with self._lock, torch.no_grad():
            out = render_view(self.model, cam, aperture_radius=radius,
                              focus_distance=float(self.focus.value) if radius > 0 else None, lens_samples=8)
        return {"rgb": out["rgb"], "depth": out["depth"], "camera": cam, "seconds": time.perf_counter() - t0}

    def display(self, out: dict) -> np.ndarray:
        """An ``(H, W, 3)`` uint8 image of a render with the GUI's look (:func:`to_display`)."""
        from rawfield.isp.encode import quantise
        from rawfield.workflows.radiance import to_display

        lk = self.look()
        img = to_display(out["rgb"], self.info["colour"], ev=lk["ev"], tonemap=lk["tonemap"],
                         white_balance=lk["white_balance"], view=lk["view"])
        return np.ascontiguousarray(quantise(img, 8).transpose(1, 2, 0))

    def _loop(self) -> None:
        while not self._stop.is_set():
            busy = False
            for cid, st in list(self._clients.items()):
                client = self.server.get_clients().get(cid)
                if client is None:
                    continue
                try:
                    moving = time.time() - st.changed < SETTLE_S
                    scale = COARSE if moving else 1.0
                    if st.done == (st.version, 1.0) or (moving and st.done == (st.version, COARSE)):
                        continue
                    version = st.version
                    out = self.render(self.camera_for(client, scale))
                    client.scene.set_background_image(self.display(out), format="jpeg", jpeg_quality=92)
                    st.done = (version, scale)
                    if scale == 1.0:
                        st.last = out
                    self.status.content = (f"render: {out['camera'].width}×{out['camera'].height} px in "
                                           f"{out['seconds']:.2f} s" + (" (moving: coarse)" if moving else ""))
                    busy = True
                except Exception as exc:  # a client that went away mid-render, a camera not yet synced
                    if "update_timestamp" not in repr(exc) and not isinstance(exc, (AssertionError, KeyError)):
                        self.status.content = f"render failed: {exc}"
            if not busy:
                time.sleep(0.02)

    # -- actions -------------------------------------------------------------------------------------
    def _current(self, client) -> dict:
        st = self._clients.get(client.client_id)
        if st is not None and st.last is not None and st.done[0] == st.version:
            return st.last
        return self.render(self.camera_for(client))

    def _save(self, client, fmt: str) -> Path:
        from rawfield.imageio import write_image
        from rawfield.radiance.views import write_exr
        from rawfield.workflows.radiance import to_display

        out = self._current(client)
        folder = self.run.renders / "viewer"
        folder.mkdir(parents=True, exist_ok=True)
        stem = time.strftime("%Y%m%d-%H%M%S")
        if fmt == "png":
            path = write_image(folder / f"{stem}.png", self.display(out))
        else:
            lk = self.look()
            lin = to_display(out["rgb"], self.info["colour"], linear=True, white_balance=lk["white_balance"])
            path = write_exr(folder / f"{stem}.exr", lin * 2.0 ** lk["ev"], out["depth"])
        self.status.content = f"saved {path.name}"
        return path

    def _add_keyframe(self, client) -> Path:
        from rawfield.radiance.keyframes import CameraPath, Keyframe, load_path

        path = self.run.root / "paths" / "viewer.json"
        cp = load_path(path) if path.is_file() else CameraPath([], fps=30.0)
        lk = self.look()
        radius = float(self.aperture.value)
        t = cp.keyframes[-1].time + 1.0 if cp.keyframes else 0.0
        cp.keyframes.append(Keyframe.from_camera(self.camera_for(client), time=t, ev=lk["ev"],
                                                 focus=float(self.focus.value) if radius > 0 else None,
                                                 aperture=radius, white_balance=lk["white_balance"]))
        if any(k.focus is None for k in cp.keyframes) and any(k.focus is not None for k in cp.keyframes):
            for k in cp.keyframes:  # a path file's focus is all numbers or all null
                k.focus = k.focus if k.focus is not None else float(self.focus.value)
        if any(k.white_balance is None for k in cp.keyframes) and any(k.white_balance is not None
                                                                      for k in cp.keyframes):
            for k in cp.keyframes:
                k.white_balance = k.white_balance if k.white_balance is not None else float(self.kelvin.value)
        cp.seconds = None
        cp.save(path)
        self.status.content = f"keyframe {len(cp.keyframes)} added to {path.name}"
        return path

    def _click(self, event) -> None:
        """Focus where the user clicked: the rendered depth at that pixel (along the optical axis)."""
        from rawfield.radiance.views import autofocus

        out = self._current(event.client)
        cam = out["camera"]
        u, v = event.screen_pos  # in [0, 1] of the canvas
        px = (min(cam.width - 1, max(0, int(u * cam.width))), min(cam.height - 1, max(0, int(v * cam.height))))
        self.focus.value = float(np.clip(autofocus(out["depth"], cam, px), self.focus.min, self.focus.max))

    def stop(self) -> None:
        self._stop.set()
        self.server.stop()


def view(run_dir: str | Path, *, host: str = "127.0.0.1", port: int = 8080, device: str | None = None,
         max_size: int | None = None, block: bool = True) -> Viewer:
    """Start the viewer of ``run_dir`` (module doc); with ``block`` serve until interrupted."""
    v = Viewer(run_dir, host=host, port=port, device=device, max_size=max_size)
    if block:
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            v.stop()
    return v
