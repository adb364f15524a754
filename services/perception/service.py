"""The perception service: a thin Zenoh node over :class:`~services.perception.system.PerceptionSystem`.

- queryable ``keys.perception_capture`` (:class:`CaptureRequest` → :class:`SceneReply`): capture
  now, answer with the scene (and the image when asked), publish both;
- publishes :class:`Scene` on ``keys.perception_scene`` when it changes (periodic captures,
  ``--period`` seconds) and after every requested capture, and :class:`CameraImage` on
  ``keys.perception_image`` with each published scene;
- subscribes to ``keys.robot_state`` (joints and gripper) and asks the robot's simulator
  ``keys.robot_scene`` (:class:`SimSceneReply`) where the objects physically are, to set its
  own copy of the world before rendering (see :mod:`services.perception.source` for why);
  detection never reads those poses.

When the robot is not reachable a capture answers ``ok=False`` with the reason; the periodic
loop waits and tries again.

Readiness: ``skillweave perception`` opens its Bus with ``ready=False``, so its liveliness token
(and ``ready`` in its health answer, which ``skillweave health perception`` and compose check)
appears only once a capture has worked — before that the camera's world may still be compiling
or the robot's simulator may be unreachable, and a "healthy" perception would answer every
capture with an error. A probe thread tries a capture every ``READY_PROBE_S`` until one works.
"""

from __future__ import annotations

import logging
import signal
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from services.perception.declared import DeclaredObject
from services.perception.system import Capture, PerceptionSystem, scene_changed
from shared.bus import Bus, BusError
from shared.messages import CaptureRequest, RobotState, Scene, SceneReply, SimSceneReply

log = logging.getLogger(__name__)

#: a simulator pose below this height (m) is a fixture parked off the table (on the floor)
OFF_TABLE_Z = -0.05

#: seconds between readiness probes (captures) until the first one works
READY_PROBE_S = 0.5


class PerceptionService:
    def __init__(
        self, bus: Bus, system: PerceptionSystem, period: float = 1.0, sync_timeout: float = 2.0
    ) -> None:
        if period < 0:
            raise ValueError("period must be >= 0 (0 = capture only on request)")
        self.bus = bus
        self.system = system
        #: the declarations as configured (declared.yaml); in simulation they follow the simulator
        self.declared_config = list(system.declared)
        self.period = period
        self.sync_timeout = sync_timeout
        self._render_thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="perception-render")
        self._state: RobotState | None = None
        self._last_published: Scene | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._ready_thread: threading.Thread | None = None
        self.captures = 0
        self.last_timings: dict[str, float] = {}

    # -- wiring -------------------------------------------------------------------------------
    def start(self) -> PerceptionService:
        k = self.bus.keys
        self.bus.subscribe(k.robot_state, RobotState, self._on_state, queue_size=10)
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
        self._render_thread.submit(self.system.camera.close).result(timeout=5.0)
        self._render_thread.shutdown(wait=True)

    def _on_state(self, state: RobotState) -> None:
        self._state = state

    # -- capturing ----------------------------------------------------------------------------
    def sync_world(self) -> None:
        """Set the camera's copy of the world to the robot's simulator (raises BusError if absent)."""
        reply = self.bus.get(self.bus.keys.robot_scene, None, SimSceneReply, timeout=self.sync_timeout)
        poses = {o.object_class if o.object_class != "unknown" else o.name: o.pose for o in reply.objects}
        known = set(self.system.camera.world.object_names)
        skipped = sorted(set(poses) - known)
        if skipped:
            log.warning("simulator objects unknown to perception's world, not rendered: %s", skipped)
        state = self._state
        self.system.camera.sync(
            q=state.q if state is not None else None,
            gripper=state.gripper if state is not None else None,
            objects={n: p for n, p in poses.items() if n in known},
        )
        self._follow_declared(poses)

    def _follow_declared(self, sim_poses: dict[str, Any]) -> None:
        """In simulation a declared fixture's configured pose is where the simulator put it.

        A person who moves the measurement unit updates its declaration; the simulator's layouts
        move (or park) it, so the declaration follows the simulator's pose, and a fixture parked
        off the table (the simulator reports it below the table) is not declared. A declaration
        the simulator says nothing about stays as configured. Detection never uses these poses.
        """
        updated: list[DeclaredObject] = []
        for d in self.declared_config:
            pose = sim_poses.get(d.object_class)
            if pose is None:
                updated.append(d)
            elif float(np.asarray(pose)[2]) > OFF_TABLE_Z:
                updated.append(DeclaredObject(d.name, d.object_class, np.asarray(pose, dtype=float)))

        def key(ds: list[DeclaredObject]) -> list[tuple[str, list[float]]]:
            return [(d.name, d.pose.tolist()) for d in ds]

        if key(updated) != key(self.system.declared):
            self.system.set_declared(updated)

    def capture(self) -> Capture:
        """Sync, render and perceive, always on the one render thread.

        An EGL (OpenGL) context is current in one thread only; requests arrive on the bus's
        worker threads and periodic captures on the loop thread, so both hand the work to
        the single render thread and wait for it.
        """
        return self._render_thread.submit(self._capture_now).result()

    def _capture_now(self) -> Capture:
        self.sync_world()
        cap = self.system.capture()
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
                ok=False, error=f"robot simulation not reachable ({exc}); is `skillweave robot` running?"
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


def run_service(args: Any) -> int:
    """``skillweave perception``: serve until interrupted."""

    from services.perception.camera import DepthNoise
    from services.perception.declared import load_declared
    from services.perception.source import SimulatedCamera
    from services.perception.system import obtain_calibration

    calibration = obtain_calibration(
        Path(args.calibration) if args.calibration else None, auto=not args.no_auto_calibrate
    )
    declared = load_declared(args.declared)
    camera = SimulatedCamera(
        width=args.width, height=args.height, noise=DepthNoise() if args.depth_noise else None
    )
    system = PerceptionSystem(camera, calibration, declared)
    # ready (liveliness token) only once a capture works: see the module docstring
    with Bus.from_args("perception", args, ready=False) as bus:
        service = PerceptionService(bus, system, period=args.period).start()
        log.info(
            "perception serving on %s (period %.1f s, calibration %s)",
            bus.keys.perception_capture,
            args.period,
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
