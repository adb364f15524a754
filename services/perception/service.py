"""The perception service: a thin Zenoh node over :class:`~services.perception.system.PerceptionSystem`.

- queryable ``keys.perception_capture`` (:class:`CaptureRequest` → :class:`SceneReply`): capture
  now, answer with the scene (and the image when asked), publish both;
- publishes :class:`Scene` on ``keys.perception_scene`` when it changes (periodic captures,
  ``--period`` seconds) and after every requested capture, and :class:`CameraImage` on
  ``keys.perception_image`` with each published scene;
- reads its frames from a :class:`~services.perception.source.CameraSource` chosen by
  configuration (``--camera sim``: the simulation package's ``camera`` module, whose simulated camera asks the
  robot's simulator for the state it renders; this service knows no simulator);
- fixtures' poses come from the declarations (``declared.yaml``), read before each capture
  from a ``declarations`` provider (the camera backend's ``make_declarations``: in simulation
  the simulator updates them when it moves a fixture, as a person would); detection never
  reads them.

When the camera cannot give a frame (the simulated one: the robot is not reachable) a capture
answers ``ok=False`` with the reason; the periodic loop waits and tries again.

Readiness: ``skillweave perception`` opens its Bus with ``ready=False``, so its liveliness token
(and ``ready`` in its health answer, which ``skillweave health perception`` and compose check)
appears only once a capture has worked — before that the camera may still be starting (the
simulated one compiling its world) or the robot's simulator may be unreachable, and a "healthy"
perception would answer every capture with an error. A probe thread tries a capture every
``READY_PROBE_S`` until one works.
"""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from services.perception.declared import DeclaredObject
from services.perception.system import Capture, PerceptionSystem, scene_changed
from shared.bus import Bus, BusError
from shared.config import PerceptionConfig
from shared.messages import CaptureRequest, Scene, SceneReply

log = logging.getLogger(__name__)

#: seconds between readiness probes (captures) until the first one works
READY_PROBE_S = 0.5


class PerceptionService:
    def __init__(
        self,
        bus: Bus,
        system: PerceptionSystem,
        period: float = 1.0,
        declarations: Callable[[], list[DeclaredObject]] | None = None,
    ) -> None:
        if period < 0:
            raise ValueError("period must be >= 0 (0 = capture only on request)")
        self.bus = bus
        self.system = system
        #: the declarations as configured (declared.yaml)
        self.declared_config = list(system.declared)
        #: where the current declarations come from before each capture (default: as configured)
        self.declarations = declarations
        self.period = period
        self._render_thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="perception-render")
        self._last_published: Scene | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._ready_thread: threading.Thread | None = None
        self.captures = 0
        self.last_timings: dict[str, float] = {}

    # -- wiring -------------------------------------------------------------------------------
    def start(self) -> PerceptionService:
        k = self.bus.keys
        self.bus.queryable(k.perception_capture, CaptureRequest, self.handle_capture)
        if self.period > 0:
            self._thread = threading.Thread(target=self._loop, name="perception-loop", daemon=True)
            self._thread.start()
            self.bus.register_worker("perception-loop", self._thread)
        if not self.bus.ready:
            self._ready_thread = threading.Thread(
                target=self._probe_ready, name="perception-ready", daemon=True
            )
            self._ready_thread.start()
        return self

    def _probe_ready(self) -> None:
        """Capture until one works, then tell the bus this service is ready (see the module doc)."""
        while not self._stop.is_set() and not self.bus.ready:
            try:
                self.publish(self.capture())
                self.bus.mark_ready()
                log.info("perception is ready: a capture worked")
                return
            except BusError as exc:
                log.debug("not ready yet: %s", exc)
            except Exception:  # noqa: BLE001 - keep probing; the error is logged
                log.exception("readiness capture failed")
            self._stop.wait(READY_PROBE_S)

    def stop(self) -> None:
        self._stop.set()
        self.bus.unregister_worker("perception-loop")
        for thread in (self._thread, self._ready_thread):
            if thread is not None:
                thread.join(timeout=5.0)
        self._render_thread.submit(self.system.camera.disconnect).result(timeout=5.0)
        self._render_thread.shutdown(wait=True)

    # -- capturing ----------------------------------------------------------------------------
    def update_declared(self, declared: list[DeclaredObject]) -> bool:
        """Use ``declared`` from now on; the segmenter's exclusions are rebuilt only when they
        changed. True when they did."""

        def key(ds: list[DeclaredObject]) -> list[tuple[str, list[float]]]:
            return [(d.name, d.pose.tolist()) for d in ds]

        if key(declared) == key(self.system.declared):
            return False
        self.system.set_declared(declared)
        return True

    def capture(self) -> Capture:
        """Sync, render and perceive, always on the one render thread.

        An EGL (OpenGL) context is current in one thread only; requests arrive on the bus's
        worker threads and periodic captures on the loop thread, so both hand the work to
        the single render thread and wait for it.
        """
        return self._render_thread.submit(self._capture_now).result()

    def _capture_now(self) -> Capture:
        frame = self.system.camera.read()
        if self.declarations is not None:
            self.update_declared(self.declarations())
        cap = self.system.process(frame)
        self.captures += 1
        self.last_timings = cap.timings
        return cap

    def publish(self, cap: Capture, force: bool = False) -> bool:
        if not force and not scene_changed(self._last_published, cap.scene):
            return False
        self.bus.publish(self.bus.keys.perception_image, cap.image, drop_if_congested=True)
        self.bus.publish(self.bus.keys.perception_scene, cap.scene)
        self._last_published = cap.scene
        return True

    def handle_capture(self, req: CaptureRequest) -> SceneReply:
        try:
            cap = self.capture()
        except BusError as exc:
            return SceneReply(
                ok=False,
                error=f"no camera frame: robot simulation not reachable ({exc}); "
                "is `skillweave robot` running?",
            )
        self.publish(cap, force=True)
        self.bus.mark_ready()
        return SceneReply(ok=True, scene=cap.scene, image=cap.image if req.include_image else None)

    def _loop(self) -> None:
        while not self._stop.wait(self.period):
            if not self.bus.ready:
                continue  # the readiness probe is capturing meanwhile
            try:
                cap = self.capture()
                self.publish(cap)
            except BusError as exc:
                log.debug("periodic capture skipped: %s", exc)
            except Exception:  # noqa: BLE001 - keep serving; the error is logged
                log.exception("periodic capture failed")


def run_service(conf: PerceptionConfig) -> int:
    """``skillweave perception``: serve until interrupted (``conf``: the camera backend, its
    calibration and declarations, the capture period; the command line builds it from flags)."""

    from services.perception.declared import load_declared
    from services.perception.source import load_camera_module
    from services.perception.system import obtain_calibration

    camera_module = load_camera_module(conf.camera)
    calibration = obtain_calibration(
        Path(conf.calibration), auto=not conf.no_auto_calibrate, camera=conf.camera
    )
    declared = load_declared(conf.declared)
    # ready (liveliness token) only once a capture works: see the module docstring
    with Bus.from_config("perception", conf, ready=False) as bus:
        camera = camera_module.make_camera_source(
            bus, width=conf.width, height=conf.height, depth_noise=conf.depth_noise
        )
        camera.connect()
        system = PerceptionSystem(camera, calibration, declared)
        make_declarations = getattr(camera_module, "make_declarations", None)
        declarations = make_declarations(camera, declared) if make_declarations is not None else None
        service = PerceptionService(bus, system, period=conf.period, declarations=declarations).start()
        log.info(
            "perception serving on %s (period %.1f s, calibration %s)",
            bus.keys.perception_capture,
            conf.period,
            calibration.method or "loaded",
        )
        stop = threading.Event()
        # SIGTERM (compose, `skillweave up`) stops as cleanly as Ctrl-C
        previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
        try:
            while not stop.wait(1.0):
                pass
        except KeyboardInterrupt:
            pass
        finally:
            signal.signal(signal.SIGTERM, previous)
            service.stop()
    log.info("perception stopped after %d captures", service.captures)
    return 0
