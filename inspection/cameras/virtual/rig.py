"""The virtual binocular metalens rig: a scene, two metalens views, one 12-bit sensor.

One capture: place the stage-carried objects (reading the stage through its public API) or the
next calibration pose, ray-cast both views, apply vignetting, the depth-dependent focused PSF and
the halo of the unfocused light, expose the sensor with shot and read noise, and ray-cast the
ground truth through the rectified left camera of the rig's own calibration.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

import inspection.cameras.virtual.optics as optics
from inspection.cameras.base import CameraBase, Capture, GroundTruth, utc_timestamp
from inspection.cameras.virtual.geometry import RigGeometry, default_geometry
from inspection.cameras.virtual.render import Rays, Surface, build_surfaces, cast
from inspection.cameras.virtual.scene import Scene, load_scene
from inspection.cameras.virtual.sensor import SensorModel
from inspection.errors import CameraError


class VirtualRig(CameraBase):
    """A simulated binocular metalens camera looking at a scene.

    Parameters
    ----------
    scene : str, Path or Scene
        A bundled scene name (``resolution-target``, ``cards``, ``inclined-sheet``,
        ``plaster-busts``, ``calibration-board``), a scene TOML file, or a :class:`Scene`.
    stage : Stage, optional
        The stage carrying the scene's stage-mounted objects; read with ``stage.position()``
        (mm) at every capture. Without one they sit at their reference position.
    seed : int
        Seed of the sensor noise (the scene's textures have their own seed in the file).
    exposure_ms, gain : float
        Sensor settings (a linear analogue gain).
    focus_mm : float
        Where the left lens is focused (sets the lens-to-sensor distance, hence fx).
    sensor : SensorModel, optional
        Sensor parameters; the default is a 12-bit CMOS with 10.5 ke⁻ full well.
    pose : int, optional
        Calibration scenes: show this pose on every capture instead of stepping through them.
    vary : dict, optional
        Dotted-key changes to the scene (``{"sheet.rotation_deg": [0, 20, 0]}``), see
        :func:`inspection.cameras.virtual.load_scene`.
    """

    def __init__(self, scene: str | Path | Scene = "resolution-target", *, stage: Any = None,
                 seed: int = 0, exposure_ms: float = 20.0, gain: float = 1.0,
                 focus_mm: float = 225.0, sensor: SensorModel | None = None,
                 pose: int | None = None, vary: dict[str, Any] | None = None) -> None:
        super().__init__()
        if not exposure_ms > 0:
            raise CameraError(f"exposure_ms must be > 0, got {exposure_ms}")
        if not gain > 0:
            raise CameraError(f"gain must be > 0, got {gain}")
        if isinstance(scene, Scene):
            if vary:
                raise CameraError("vary applies to a scene name or file, not a Scene object")
            self.scene = scene
        else:
            self.scene = load_scene(scene, vary=vary)
        self.vary = dict(vary or {})
        if pose is not None and not 0 <= pose < len(self.scene.poses):
            raise CameraError(f"pose {pose} out of range: scene {self.scene.name!r} has "
                              f"{len(self.scene.poses)} poses")
        self.stage = stage
        self.seed = int(seed)
        self.exposure_ms = float(exposure_ms)
        self.gain = float(gain)
        self.geometry: RigGeometry = default_geometry(focus_mm=focus_mm)
        self.sensor = sensor or SensorModel()
        self.pose = pose
        self._rng = np.random.default_rng(self.seed)
        self._surfaces: list[Surface] | None = None
        self._rays: dict[str, Rays] = {}
        self._vignette: dict[str, np.ndarray] = {}
        self._calibration = None
        self._truth_rays: Rays | None = None

    # -- the calibration that describes this rig -------------------------------------------
    @property
    def calibration(self):
        """The :class:`ocfn.calibration.Calibration` of this rig (exact, from its geometry)."""
        if self._calibration is None:
            from ocfn.calibration import Calibration, ViewCalibration

            g = self.geometry
            views = [ViewCalibration(roi=g.view(n).roi, K=g.K(n), dist=g.dist(n))
                     for n in ("left", "right")]
            meta = g.metadata()
            meta["created_by"] = "virtual rig (exact geometry, not fitted)"
            meta["bit_depth"] = self.sensor.bits  # 12-bit values, unshifted in uint16
            meta["veil"] = self.design_veil()
            self._calibration = Calibration(raw_size=g.raw_size, pixel_pitch_mm=g.pixel_pitch_mm,
                                            left=views[0], right=views[1], R=g.R, T=g.T,
                                            metadata=meta)
        return self._calibration

    def design_veil(self) -> dict:
        """The veil of unfocused light as designed (``ocfn.veil``): focusing efficiency, the
        halo disc's diameter on the sensor and the sensor's black level (its dark current adds
        well under 1 DN). ``ocfn veil`` measures the same from a capture of the ``veil-target``
        scene."""
        g = self.geometry
        return {"efficiency": float(optics.FOCUSING_EFFICIENCY),
                "diameter_px": float(optics.halo_kernel_diameter_px(
                    aperture_mm=g.aperture_mm, pixel_pitch_mm=g.pixel_pitch_mm)),
                "black_level_dn": float(self.sensor.black_level_dn),
                "measured_from": "design (virtual rig)"}

    def write_calibration(self, path: str | os.PathLike) -> Path:
        """Write :attr:`calibration` as JSON (atomically); returns the path."""
        from ocfn.calibration import save_calibration

        return save_calibration(self.calibration, path)

    def identity(self) -> dict[str, Any]:
        out = {"type": "virtual", "scene": self.scene.name, "seed": self.seed,
               "exposure_ms": self.exposure_ms, "gain": self.gain,
               "focus_mm": self.geometry.focus_mm}
        if self.vary:
            out["vary"] = dict(self.vary)
        return out

    # -- rendering ------------------------------------------------------------------------
    def _view_rays(self, name: str) -> Rays:
        if name not in self._rays:
            g = self.geometry
            x, y = g.normalized_grid(name)
            rot, trans = g.camera_pose(name)
            self._rays[name] = Rays.from_normalized(
                x, y, rotation=rot, translation=trans, K=g.K(name), dist=g.dist(name),
                pixel_angle=g.pixel_pitch_mm / g.sensor_distance_mm)
            self._vignette[name] = optics.vignetting(x, y)
        return self._rays[name]

    def _rectified_rays(self) -> Rays:
        """Rays of the rectified left camera (``R1``, ``P1`` of ``ocfn.rectify.Rectifier``)."""
        if self._truth_rays is None:
            from ocfn.rectify import Rectifier

            rect = Rectifier(self.calibration)
            r1, p1 = np.asarray(rect.R1, float), np.asarray(rect.P1, float)
            w, h = self.geometry.left.roi[2], self.geometry.left.roi[3]
            if hasattr(rect, "size"):
                w, h = rect.size
            u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
            x = (u - np.float32(p1[0, 2])) / np.float32(p1[0, 0])
            y = (v - np.float32(p1[1, 2])) / np.float32(p1[1, 1])
            k = p1[:3, :3]
            self._truth_rays = Rays.from_normalized(
                x, y, rotation=r1, translation=np.zeros(3), K=k, dist=np.zeros(5),
                pixel_angle=1.0 / float(p1[0, 0]))
        return self._truth_rays

    def _surfaces_now(self, frame_index: int) -> tuple[list[Surface], dict[str, Any]]:
        """Place stage-mounted objects and the current pose; returns the surfaces and facts."""
        if self._surfaces is None:
            self._surfaces = build_surfaces(self.scene)
        facts: dict[str, Any] = {}
        if self.scene.stage_mounted:
            position = None
            if self.stage is not None:
                position = float(self.stage.position())
                facts["stage_position_mm"] = position
            for surf in self._surfaces:
                mount = surf.spec.stage
                if mount is None:
                    continue
                offset = 0.0 if position is None else position - mount.reference_position_mm
                cx, cy, _ = surf.spec.center_mm
                surf.place((cx, cy, mount.depth_at_reference_mm + offset))
                facts[f"{surf.spec.label}_depth_mm"] = mount.depth_at_reference_mm + offset
        if self.scene.poses:
            index = self.pose if self.pose is not None else frame_index % len(self.scene.poses)
            pose = self.scene.poses[index]
            for surf in self._surfaces:
                if surf.spec.name == pose.object:
                    surf.place(pose.center_mm, pose.rotation_deg)
            facts["pose"] = index
        return self._surfaces, facts

    def render(self, *, frame_index: int | None = None) -> tuple[np.ndarray, GroundTruth, dict]:
        """Noise-free relative irradiance on the whole sensor, the ground truth, and facts.

        Irradiance is relative: 1 is a white Lambertian surface, fully lit, on the lens axis.
        """
        g = self.geometry
        surfaces, facts = self._surfaces_now(self.frame_count if frame_index is None
                                             else frame_index)
        w_raw, h_raw = g.raw_size
        scene_light = np.zeros((h_raw, w_raw), np.float32)
        focused = np.zeros((h_raw, w_raw), np.float32)
        f_number = g.sensor_distance_mm / g.aperture_mm
        for name in ("left", "right"):
            rays = self._view_rays(name)
            radiance, depth, _ = cast(surfaces, rays, scene=self.scene)
            radiance *= self._vignette[name]
            blur = optics.blur_diameter_px(
                depth, focal_length_mm=g.view(name).focal_length_mm,
                sensor_distance_mm=g.sensor_distance_mm, aperture_mm=g.aperture_mm,
                pixel_pitch_mm=g.pixel_pitch_mm)
            core = optics.apply_defocus(radiance, blur, f_number=f_number,
                                        wavelength_um=g.wavelength_nm / 1000.0,
                                        pixel_um=g.pixel_pitch_mm * 1000.0)
            x, y, w, h = g.view(name).roi
            scene_light[y:y + h, x:x + w] = radiance
            focused[y:y + h, x:x + w] = core
        halo = optics.apply_halo(scene_light, diameter_px=optics.halo_kernel_diameter_px(
            aperture_mm=g.aperture_mm, pixel_pitch_mm=g.pixel_pitch_mm))
        eta = np.float32(optics.FOCUSING_EFFICIENCY)
        irradiance = eta * focused + (np.float32(1.0) - eta) * halo
        truth = self.ground_truth(surfaces)
        return irradiance, truth, facts

    def ground_truth(self, surfaces: list[Surface] | None = None) -> GroundTruth:
        """Depth (mm, rectified left camera) and labels of the surfaces as placed now."""
        if surfaces is None:
            surfaces, _ = self._surfaces_now(self.frame_count)
        _, depth, labels = cast(surfaces, self._rectified_rays(), shade=False)
        depth[~np.isfinite(depth)] = np.nan
        names = {s.label_id: s.spec.label for s in surfaces}
        return GroundTruth(depth, labels, names)

    def capture(self, *, seed: int | None = None, pose: int | None = None) -> Capture:
        """Render and expose one raw frame (uint16, 12-bit) with its ground truth.

        ``seed`` draws this frame's sensor noise from its own generator (so a frame is
        reproducible from its seed alone, e.g. when a run is resumed); ``pose`` shows that
        calibration pose instead of the next one.
        """
        self._check_open()
        stamp = utc_timestamp()
        irradiance, truth, facts = self.render(frame_index=pose)
        rng = self._rng if seed is None else np.random.default_rng(seed)
        frame = self.sensor.expose(irradiance, exposure_ms=self.exposure_ms, gain=self.gain,
                                   rng=rng)
        self.frame_count += 1
        meta = {"exposure_ms": self.exposure_ms, "gain": self.gain, "timestamp_utc": stamp,
                "frame_count": self.frame_count, "scene": self.scene.name, "seed": self.seed,
                "bit_depth": self.sensor.bits}
        meta.update(facts)
        return Capture(frame, meta, truth)
