"""The live viser scene of the booth.

Every node is created once in :meth:`StationScene.__init__`; a thread of its own then reads
the runtime's latest snapshot at ``rate_hz`` (30-60 Hz) and only moves nodes, batched in
``server.atomic()`` (style.md 8). Nothing here runs in, or waits for, the loop thread.
The plots (apex against reference, contact force through the motors) are drawn by the
kiosk page from the telemetry WebSocket; the viser page carries no GUI control.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

import numpy as np
import viser

from app.scene.geometry import (
    BALL_RADIUS,
    ball_world,
    flight_position,
    hexapod_segments,
    platform_world,
    rotvec_to_wxyz,
)
from app.scene.guard import guard_scene
from app.station.contracts import RuntimeView
from app.station.limits import TUBE_APEX_MAX
from app.station.telemetry import Snapshot
from app.tflex.description import TFLEX, TFlexDescription

TUBE_HEIGHT = TUBE_APEX_MAX  # m, the 1D tube above the platform (the operator table's)
TUBE_RADIUS = 0.04  # 80 mm tube (physics.md "Air resistance")
TRAIL_POINTS = 12  # 0.4 s of trail at 30 Hz: the ball's path, not a column of dots
CAMERA_FOV_DEG = 40.0  # vertical field of view
CAMERA_VIEW_HEIGHT = 1.5  # m of height in view at the platform's distance
CAMERA_PLATFORM_AT = 0.28  # where the platform sits in the view, from the bottom


@dataclass(frozen=True)
class PlateShape:
    """The lumped plant's plate: length (x), width (y), thickness (m)."""

    length: float
    width: float
    thickness: float


@dataclass(frozen=True)
class HexapodShape:
    description: TFlexDescription = TFLEX


Shape = PlateShape | HexapodShape


class StationScene:
    """The booth's 3D scene on a viser server, fed by a runtime
    (:class:`~app.station.runtime.RuntimeView`)."""

    def __init__(
        self,
        server: viser.ViserServer,
        runtime: RuntimeView,
        shape: Shape,
        rate_hz: float = 30.0,
    ) -> None:
        self.server = server
        self.input_guard = guard_scene(server)  # no share tunnel, malformed input dropped
        self.runtime = runtime
        self.shape = shape
        self.rate_hz = rate_hz
        self.show_estimate = False
        """Beside the simulator's ball, the controller's estimated flight as a wireframe
        ball (a replay sets it: where the station believed the ball was)."""
        self.frames = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._trail: deque[np.ndarray] = deque(maxlen=TRAIL_POINTS)
        desc = shape.description if isinstance(shape, HexapodShape) else TFLEX
        self.neutral_height = desc.neutral_height
        self._build(desc)

    # ---- nodes, created once ------------------------------------------------------
    def _build(self, desc: TFlexDescription) -> None:
        sc = self.server.scene
        self.server.gui.configure_theme(show_logo=False, show_share_button=False)
        cam = self.server.initial_camera
        # Framed on what moves: from the front (the 2D motion in x runs across the
        # screen), a little to the side and above; 1.5 m of height in view, the platform
        # at 28 % from the bottom (above the kiosk's plots) and a 1 m bounce below the top.
        h = self.neutral_height
        look = np.array([0.0, 0.0, h + CAMERA_VIEW_HEIGHT * (0.5 - CAMERA_PLATFORM_AT)])
        distance = CAMERA_VIEW_HEIGHT / (2.0 * np.tan(np.radians(CAMERA_FOV_DEG) / 2.0))
        direction = np.array([0.25, -0.95, 0.18])
        position = look + distance * direction / np.linalg.norm(direction)
        cam.fov = float(np.radians(CAMERA_FOV_DEG))
        cam.position = (float(position[0]), float(position[1]), float(position[2]))
        cam.look_at = (0.0, 0.0, float(look[2]))
        cam.up = (0.0, 0.0, 1.0)
        sc.set_up_direction("+z")
        sc.add_grid("/floor", width=2.0, height=2.0, cell_size=0.1, position=(0.0, 0.0, 0.0))
        self._build_robot(desc)
        h = self.neutral_height
        self._ball = sc.add_icosphere(
            "/ball", radius=BALL_RADIUS, color=(205, 230, 40), position=(0.0, 0.0, -1.0)
        )
        self._estimate = sc.add_icosphere(
            "/ball_estimate",
            radius=BALL_RADIUS,
            color=(255, 150, 40),
            wireframe=True,
            position=(0.0, 0.0, -1.0),
            visible=False,
        )
        self._trail_node = sc.add_point_cloud(
            "/trail",
            np.zeros((TRAIL_POINTS, 3), dtype=np.float32) - np.array([0, 0, 10.0], np.float32),
            (205, 230, 40),
            point_size=0.008,
            point_shape="circle",
        )
        self._tube = sc.add_cylinder(
            "/tube",
            radius=TUBE_RADIUS,
            height=TUBE_HEIGHT,
            color=(200, 220, 255),
            opacity=0.15,
            side="double",
            position=(0.0, 0.0, h + TUBE_HEIGHT / 2),
            cast_shadow=False,
        )
        self._ref = sc.add_cylinder(
            "/reference",
            radius=0.08,
            height=0.003,
            color=(255, 90, 60),
            opacity=0.6,
            position=(0.0, 0.0, h + 0.5),
            cast_shadow=False,
        )
        self._ref_label = sc.add_label("/reference/label", "reference", position=(0.1, 0, 0))
        self._target = sc.add_cylinder(
            "/target",
            radius=0.03,
            height=0.002,
            color=(255, 90, 60),
            position=(0.0, 0.0, h + 0.002),
            visible=False,
            cast_shadow=False,
        )

    def _build_robot(self, desc: TFlexDescription) -> None:
        """The hexapod (base, motors, cranks, rods, platform) or the lumped plant's plate."""
        sc = self.server.scene
        h = self.neutral_height
        self._hex = isinstance(self.shape, HexapodShape)
        if isinstance(self.shape, HexapodShape):
            sc.add_cylinder(
                "/base",
                radius=desc.base_radius + 0.04,
                height=0.02,
                color=(70, 74, 82),
                position=(0.0, 0.0, -0.01),
            )
            for i, b in enumerate(desc.base_points):
                sc.add_box(
                    f"/base/motor{i}",
                    color=(40, 40, 48),
                    dimensions=(0.06, 0.06, 0.06),
                    position=(float(b[0]), float(b[1]), 0.04),
                    wxyz=rotvec_to_wxyz(np.array([0.0, 0.0, desc.hinge_angles[i]])),
                )
            cranks, rods = hexapod_segments(desc, np.zeros(6), np.zeros(6))
            self._cranks = sc.add_line_segments("/cranks", cranks, (230, 140, 30), thickness=0.018)
            self._rods = sc.add_line_segments("/rods", rods, (190, 190, 200), thickness=0.008)
            self._platform = sc.add_frame("/platform", show_axes=False, position=(0.0, 0.0, h))
            sc.add_cylinder(
                "/platform/disc",
                radius=desc.platform_disc_radius,
                height=desc.anchor_depth,
                color=(50, 110, 200),
                position=(0.0, 0.0, -desc.anchor_depth / 2),
            )
        else:
            p = self.shape
            sc.add_box(
                "/pedestal",
                color=(70, 74, 82),
                dimensions=(0.2, 0.2, h - 0.05),
                position=(0.0, 0.0, (h - 0.05) / 2),
            )
            self._platform = sc.add_frame("/platform", show_axes=False, position=(0.0, 0.0, h))
            sc.add_box(
                "/platform/plate",
                color=(50, 110, 200),
                dimensions=(p.length, p.width, p.thickness),
                position=(0.0, 0.0, -p.thickness / 2),
            )

    # ---- per frame: only move nodes -----------------------------------------------
    def update(self, snap: Snapshot) -> None:
        """Move the nodes to ``snap`` (one batched message)."""
        h = self.neutral_height
        pose = np.asarray(snap.platform_pose, dtype=float)
        pos, _ = platform_world(pose, h)
        s = snap.settings
        with self.server.atomic():
            self._platform.position = pos
            self._platform.wxyz = rotvec_to_wxyz(pose[3:6])
            if self._hex and snap.joints is not None and isinstance(self.shape, HexapodShape):
                cranks, rods = hexapod_segments(
                    self.shape.description, pose, np.asarray(snap.joints)
                )
                self._cranks.points = cranks.astype(np.float32)
                self._rods.points = rods.astype(np.float32)
            ball = None
            if snap.ball_position is not None and snap.ball_position[2] > -0.5:
                ball = np.asarray(snap.ball_position)  # the simulator's truth
            elif snap.ball_flight is not None:
                ball = flight_position(snap.ball_flight, snap.plant_time)  # the estimate
            if ball is not None:
                b = ball_world(ball, h)
                self._ball.position = b
                self._ball.visible = True
                self._trail.append(b)
            else:
                self._ball.visible = False
                self._trail.clear()
            beside = self.show_estimate and snap.ball_flight is not None
            if beside and snap.ball_flight is not None:
                est = flight_position(snap.ball_flight, snap.plant_time)
                self._estimate.position = ball_world(est, h)
            self._estimate.visible = beside
            if self._trail:
                pts = np.asarray(self._trail, dtype=np.float32)
                pad = np.repeat(pts[:1], TRAIL_POINTS - len(pts), axis=0)
                self._trail_node.points = np.concatenate([pad, pts])
            self._trail_node.visible = bool(self._trail)
            self._tube.visible = s.mode == "1d"
            self._ref.position = (
                s.x_target if s.mode == "2d" else 0.0,
                0.0,
                h + s.reference_height,
            )
            self._target.visible = s.mode == "2d"
            self._target.position = (s.x_target, 0.0, h + 0.002)
        self.frames += 1

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        last_seq = -1
        while not self._stop.wait(period):
            snap = self.runtime.snapshot()
            if snap.seq == last_seq:
                continue
            last_seq = snap.seq
            try:
                self.update(snap)
            except Exception as exc:  # a scene error must not end the scene thread
                print(f"scene: update failed: {exc}")

    def start(self) -> None:
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="station-scene", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
