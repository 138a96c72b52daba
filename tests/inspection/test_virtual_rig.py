"""The virtual rig: geometry, ground truth, optics, sensor noise, scenes and the stage coupling."""

from __future__ import annotations

import numpy as np
import pytest

from inspection.cameras import VirtualRig
from inspection.cameras.virtual import SCENE_NAMES, SensorModel, load_scene, optics, parse_scene
from inspection.cameras.virtual.geometry import default_geometry, sensor_distance_mm
from inspection.errors import CameraError


def _scene(objects, **extra):
    return parse_scene({"name": "test", "seed": 1, "objects": objects, **extra})


def _point_scene(z_mm, size_mm=0.06):
    # a tiny white square on nothing: the rendered image is the rig's point-spread function
    return _scene([{"name": "dot", "center_mm": [0.0, 0.0, z_mm], "size_mm": [size_mm, size_mm],
                    "texture": {"kind": "paper", "albedo": 1.0, "grain": 0.0,
                                "texel_mm": 0.01}}],
                  lighting={"ambient": 1.0})


# -- geometry -------------------------------------------------------------------------------

def test_pixel_rays_invert_the_projection():
    g = default_geometry()
    for view in ("left", "right"):
        x, y = g.normalized_grid(view)
        rows, cols = np.meshgrid([0, 300, 599, 1199], [0, 450, 1199], indexing="ij")
        rot, trans = g.camera_pose(view)
        rays_cam = np.stack([x[rows, cols], y[rows, cols], np.ones(rows.shape)], -1)
        points = (rays_cam.reshape(-1, 3) * 250.0 - trans) @ rot  # back to the rig frame
        px = g.project(points, view)
        np.testing.assert_allclose(px[:, 0], cols.ravel(), atol=1e-3)
        np.testing.assert_allclose(px[:, 1], rows.ravel(), atol=1e-3)


def test_geometry_follows_the_thin_lens_and_the_paper():
    g = default_geometry(focus_mm=212.5)
    assert g.sensor_distance_mm == pytest.approx(1 / (1 / 9.962 - 1 / 212.5))
    assert g.sensor_distance_mm == pytest.approx(10.45, abs=0.01)  # the paper: ≈ 10.5 mm
    assert g.fx_px == pytest.approx(g.sensor_distance_mm / 0.0024)
    assert np.linalg.norm(g.T) == pytest.approx(4.0)
    # the lens axes are one baseline apart on the sensor
    axis_l = g.left.roi[0] + g.K("left")[0, 2]
    axis_r = g.right.roi[0] + g.K("right")[0, 2]
    assert axis_r - axis_l == pytest.approx(4.0 / 0.0024, abs=0.5)
    with pytest.raises(CameraError, match="must exceed the focal length"):
        sensor_distance_mm(9.962, 5.0)


def test_rendered_corners_land_where_the_pinhole_model_projects_them():
    # the printed corners of a tilted chessboard, found with sub-pixel accuracy in the
    # noise-free rendering, sit where the distorted pinhole model projects their 3D positions
    from inspection.calibrate import find_corners
    from inspection.cameras.virtual.scene import rotation_matrix

    rig = VirtualRig("calibration-board", pose=5)
    irradiance, _, _ = rig.render()
    pose = rig.scene.poses[5]
    rot = rotation_matrix(pose.rotation_deg)
    i, j = np.meshgrid(np.arange(1, 10), np.arange(1, 7))
    s_mm, q_mm = 4.0 + 4.0 * i.ravel() - 24.0, 4.0 + 4.0 * j.ravel() - 18.0
    points = np.asarray(pose.center_mm) + s_mm[:, None] * rot[:, 0] + q_mm[:, None] * rot[:, 1]
    g = rig.geometry
    for view in ("left", "right"):
        x0, y0, w, h = g.view(view).roi
        found = find_corners((irradiance[y0:y0 + h, x0:x0 + w] * 4000).astype(np.uint16), (9, 6))
        assert found is not None
        err = np.linalg.norm(found.reshape(-1, 2) - g.project(points, view), axis=1)
        assert err.max() < 0.15, (view, err.max())


# -- optics ---------------------------------------------------------------------------------

def test_psf_core_carries_the_focusing_efficiency():
    # render a point at the focus distance: 74 % of the light in the Airy core, rest a halo
    rig = VirtualRig(_point_scene(225.0), seed=0)
    irradiance, _, _ = rig.render()
    g = rig.geometry
    x0, y0, w, h = g.left.roi
    u, v = g.project(np.array([[0.0, 0.0, 225.0]]), "left")[0]
    iu, iv = int(round(u)) + x0, int(round(v)) + y0
    yy, xx = np.mgrid[0:irradiance.shape[0], 0:irradiance.shape[1]]
    r = np.hypot(xx - iu, yy - iv)
    # only the left lens images this point: total = everything within the halo around it
    total = irradiance[r < 700].sum()
    core = irradiance[r <= 5].sum()
    assert core / total == pytest.approx(optics.FOCUSING_EFFICIENCY, abs=0.02)
    ring = irradiance[(r > 5) & (r <= 40)].sum()
    assert ring / total < 0.02  # the other 26 % is spread wide, not a shoulder on the core


def test_airy_kernel_first_dark_ring():
    kern = optics.airy_kernel(f_number=4.0, wavelength_um=0.532, pixel_um=0.5, radius_px=12)
    assert kern.sum() == pytest.approx(1.0)
    centre = kern.shape[0] // 2
    profile = kern[centre, centre:]
    first_zero_px = 1.22 * 0.532 * 4.0 / 0.5  # 1.22 λ N
    assert np.argmin(profile[:8]) == pytest.approx(first_zero_px, abs=1.0)


def test_defocus_grows_away_from_the_focus():
    g = default_geometry(focus_mm=225.0)
    kwargs = dict(focal_length_mm=9.962, sensor_distance_mm=g.sensor_distance_mm,
                  aperture_mm=2.6, pixel_pitch_mm=0.0024)
    c = optics.blur_diameter_px(np.array([180.0, 212.5, 225.0, 250.0, 270.0], np.float32),
                                **kwargs)
    assert c[2] == pytest.approx(0.0, abs=1e-3)
    assert c[0] > c[1] > c[2] and c[4] > c[3] > c[2]
    # thin lens: c ≈ A v |1/z − 1/s| / pitch
    assert c[4] == pytest.approx(2.6 * g.sensor_distance_mm * (1 / 225 - 1 / 270) / 0.0024,
                                 rel=0.02)
    assert c.dtype == np.float32


def test_vignetting_darkens_the_corners():
    x, y = default_geometry().normalized_grid("left")
    vig = optics.vignetting(x, y)
    r2 = x * x + y * y
    corner = np.unravel_index(np.argmax(r2), r2.shape)  # cos⁴θ and the 10 % edge fall-off
    assert vig.max() == pytest.approx(1.0, abs=1e-3)
    assert vig[corner] == pytest.approx(0.9 / (1 + r2[corner]) ** 2, rel=1e-4)
    assert vig[corner] < 0.85


# -- sensor ---------------------------------------------------------------------------------

def test_sensor_noise_statistics(rng):
    sensor = SensorModel()
    irr = np.full((400, 500), 0.25, np.float32)
    dn = sensor.expose(irr, exposure_ms=20.0, gain=2.0, rng=rng).astype(np.float64)
    lam = 0.25 * sensor.photon_rate_e_per_ms * 20.0 + sensor.dark_current_e_per_ms * 20.0
    k = 2.0 / sensor.conversion_e_per_dn
    assert dn.mean() == pytest.approx(sensor.black_level_dn + lam * k, rel=2e-3)
    expected_var = (lam + sensor.read_noise_e ** 2) * k ** 2 + 1 / 12  # shot + read + quantiser
    assert dn.var() == pytest.approx(expected_var, rel=0.03)
    # dim pixels follow the exact Poisson law (variance = mean in electrons)
    dim = sensor.expose(np.full((400, 500), 0.0005, np.float32), exposure_ms=20.0, gain=1.0,
                        rng=rng).astype(np.float64)
    e = (dim - sensor.black_level_dn) * sensor.conversion_e_per_dn
    lam_dim = 0.0005 * sensor.photon_rate_e_per_ms * 20 + sensor.dark_current_e_per_ms * 20
    assert e.mean() == pytest.approx(lam_dim, rel=0.05)


def test_sensor_quantises_to_12_bits_and_saturates(rng):
    sensor = SensorModel()
    dn = sensor.expose(np.array([[0.0, 10.0]], np.float32), exposure_ms=20.0, gain=4.0, rng=rng)
    assert dn.dtype == np.uint16 and dn.max() == 4095
    with pytest.raises(CameraError, match="exposure_ms"):
        sensor.expose(np.zeros((2, 2), np.float32), exposure_ms=0.0, gain=1.0, rng=rng)
    with pytest.raises(CameraError, match="gain"):
        sensor.expose(np.zeros((2, 2), np.float32), exposure_ms=1.0, gain=-1.0, rng=rng)
    with pytest.raises(CameraError, match="bits"):
        SensorModel(bits=20)


# -- whole frames ---------------------------------------------------------------------------

def test_capture_is_reproducible_with_a_seed():
    a = VirtualRig("inclined-sheet", seed=5)
    b = VirtualRig("inclined-sheet", seed=5)
    c = VirtualRig("inclined-sheet", seed=6)
    fa, fb, fc = a.capture(), b.capture(), c.capture()
    assert fa.frame.shape == (1300, 3072) and fa.frame.dtype == np.uint16
    assert fa.frame.max() <= 4095
    np.testing.assert_array_equal(fa.frame, fb.frame)
    assert not np.array_equal(fa.frame, fc.frame)
    diff = fa.frame.astype(float) - fc.frame.astype(float)
    assert 5 < diff.std() < 60  # only the noise differs: a few tens of DN
    for key in ("exposure_ms", "gain", "timestamp_utc", "frame_count"):
        assert key in fa.metadata
    np.testing.assert_array_equal(fa.truth.depth_mm, fc.truth.depth_mm, strict=True)


def test_ground_truth_matches_the_analytic_depth():
    from ocfn.rectify import Rectifier

    rig = VirtualRig("inclined-sheet")
    truth = rig.ground_truth()
    rect = Rectifier(rig.calibration)
    assert truth.depth_mm.shape == (rect.size[1], rect.size[0])
    assert truth.depth_mm.dtype == np.float32
    sheet = rig.scene.object("sheet")
    from inspection.cameras.virtual.scene import rotation_matrix

    n = rotation_matrix(sheet.rotation_deg)[:, 2]
    c = np.asarray(sheet.center_mm)
    mask = truth.mask("sheet")
    vs, us = np.nonzero(mask)
    pick = np.linspace(0, len(us) - 1, 50).astype(int)
    p1 = rect.P1
    d_rect = np.stack([(us[pick] - p1[0, 2]) / p1[0, 0], (vs[pick] - p1[1, 2]) / p1[1, 1],
                       np.ones(len(pick))], 1)
    d_left = d_rect @ rect.R1  # R1ᵀ d for each row
    z_rect = (n @ c) / (d_left @ n)  # the ray parameter is Z in the rectified camera
    np.testing.assert_allclose(truth.depth_mm[vs[pick], us[pick]], z_rect, rtol=2e-6)
    assert truth.label_names[int(truth.labels[vs[0], us[0]])] == "sheet"


def test_cards_stand_at_their_nominal_depths():
    rig = VirtualRig("cards")
    truth = rig.ground_truth()
    for label, nominal in zip(["8", "9", "10", "J", "Q", "K"], range(220, 280, 10), strict=True):
        mask = truth.mask(label)
        assert mask.sum() > 5000, label  # each card shows a strip
        assert np.median(truth.depth_mm[mask]) == pytest.approx(nominal, abs=0.05)
    assert np.isfinite(truth.depth_mm).all()  # the board behind fills the rest


class _CountingStage:
    """A stand-in that only offers the public ``position()`` call."""

    def __init__(self, position_mm):
        self.position_mm = position_mm
        self.calls = 0

    def position(self):
        self.calls += 1
        return self.position_mm


def test_stage_carried_target_follows_the_stage_position():
    stage = _CountingStage(0.0)
    rig = VirtualRig("resolution-target", stage=stage)
    near = rig.ground_truth()
    stage.position_mm = 0.99
    far = rig.ground_truth()
    assert stage.calls == 2
    panel = near.mask("panel") & far.mask("panel")
    shift = np.median(far.depth_mm[panel] - near.depth_mm[panel])
    assert shift == pytest.approx(0.99, abs=1e-4)  # moving forward moves the target away


def test_sim_stage_moves_the_rendered_target():
    from stage import open_stage

    with open_stage("sim://?time_scale=200") as stage:
        stage.home()
        rig = VirtualRig("resolution-target", stage=stage, seed=1)
        a = rig.capture()
        stage.move_absolute(2.0)
        b = rig.capture()
    assert a.metadata["panel_depth_mm"] == pytest.approx(212.5, abs=1e-3)
    assert b.metadata["panel_depth_mm"] == pytest.approx(214.5, abs=1e-3)
    assert b.metadata["stage_position_mm"] == pytest.approx(2.0, abs=1e-3)
    panel = a.truth.mask("panel")
    assert np.median(b.truth.depth_mm[panel] - a.truth.depth_mm[panel]) == pytest.approx(
        2.0, abs=1e-3)
    # the image changed: the panel is farther, smaller and differently blurred
    assert np.abs(a.frame.astype(float) - b.frame.astype(float)).mean() > 20


def test_calibration_describes_the_rig(tmp_path):
    from ocfn.calibration import load_calibration

    rig = VirtualRig("cards")
    cal = rig.calibration
    assert cal.raw_size == (3072, 1300) and cal.pixel_pitch_mm == 0.0024
    assert cal.baseline_mm == pytest.approx(4.0)
    assert cal.metadata["focal_length_mm"] == {"left": 9.962, "right": 9.958}
    path = rig.write_calibration(tmp_path / "calib.json")
    assert load_calibration(path) == cal


# -- scenes ---------------------------------------------------------------------------------

@pytest.mark.parametrize("name", SCENE_NAMES)
def test_bundled_scenes_load(name):
    scene = load_scene(name)
    assert scene.name == name and scene.objects
    if name == "calibration-board":
        assert len(scene.poses) >= 12
    if name == "resolution-target":
        assert scene.object("panel").stage.depth_at_reference_mm == 212.5


@pytest.mark.parametrize("data, match", [
    ({"objects": [{"name": "a", "center_mm": [0, 0, 1], "size_mm": [1, 1]}]}, "'name'"),
    ({"name": "s"}, "'objects'"),
    ({"name": "s", "objects": [{"name": "a", "shape": "cone"}]}, "shape"),
    ({"name": "s", "objects": [{"name": "a", "center_mm": [0, 0]}]}, "center_mm"),
    ({"name": "s", "objects": [{"name": "a", "center_mm": [0, 0, 1], "size_mm": [1, -1]}]},
     "> 0 mm"),
    ({"name": "s", "objects": [{"name": "a", "center_mm": [0, 0, 1], "size_mm": [1, 1],
                                "texture": {"kind": "marble"}}]}, "texture.kind"),
    ({"name": "s", "objects": [{"name": "a", "center_mm": [0, 0, 1], "size_mm": [1, 1]}] * 2},
     "unique"),
    ({"name": "s", "objects": [{"name": "a", "center_mm": [0, 0, 1], "size_mm": [1, 1]}],
      "poses": [{"object": "b", "center_mm": [0, 0, 1]}]}, "poses"),
    ({"name": "s", "objects": [{"name": "a", "center_mm": [0, 0, 1], "size_mm": [1, 1]}],
      "lighting": {"ambient": 2.0}}, "ambient"),
])
def test_bad_scene_data_is_rejected(data, match):
    with pytest.raises(CameraError, match=match):
        parse_scene(data, source="bad.toml")


def test_scene_files_by_path(tmp_path):
    path = tmp_path / "one.toml"
    path.write_text('name = "one"\n[[objects]]\nname = "wall"\ncenter_mm = [0, 0, 300]\n'
                    'size_mm = [200, 200]\n')
    assert load_scene(path).object("wall").extent_mm == (200.0, 200.0)
    (tmp_path / "bad.toml").write_text("name = ")
    with pytest.raises(CameraError, match="not valid TOML"):
        load_scene(tmp_path / "bad.toml")
    with pytest.raises(CameraError, match="pose 99 out of range"):
        VirtualRig("calibration-board", pose=99)


def test_rendered_disparity_is_unbiased():
    # the resolution test needs 0.01 px: features tracked from the rectified left to the
    # rectified right view of a noise-free frame shift by fx·B/Z of the true depth
    import cv2

    from ocfn.calibration import split_views
    from ocfn.rectify import Rectifier

    rig = VirtualRig("resolution-target")
    irradiance, truth, _ = rig.render()
    rect = Rectifier(rig.calibration)
    left, right = rect.rectify(*split_views(irradiance, rig.calibration))
    scale = 255.0 / max(float(left.max()), float(right.max()))
    l8, r8 = (np.clip(v * scale, 0, 255).astype(np.uint8) for v in (left, right))
    fx, baseline = rect.P1[0, 0], -rect.P2[0, 3] / rect.P2[0, 0]
    pts = cv2.goodFeaturesToTrack(l8[200:1000, 200:1000], 300, 0.01, 20).astype(np.float32)
    pts += np.float32(200)
    guess = pts.copy()
    guess[:, 0, 0] -= fx * baseline / 212.5
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-6)
    found, status, _ = cv2.calcOpticalFlowPyrLK(l8, r8, pts, guess, winSize=(31, 31), maxLevel=0,
                                                flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
                                                criteria=criteria)
    ok = status.ravel() == 1
    shift = (pts - found).reshape(-1, 2)[ok]
    at = np.rint(pts.reshape(-1, 2)[ok]).astype(int)
    expected = fx * baseline / truth.depth_mm[at[:, 1], at[:, 0]]
    assert ok.sum() > 200
    assert abs(np.median(shift[:, 0] - expected)) < 0.01
    assert abs(np.median(shift[:, 1])) < 0.01  # rectified: no vertical disparity


def test_recipes_vary_a_scene_without_copying_it():
    from inspection.cameras import open_camera

    rig = open_camera({"type": "virtual", "scene": "inclined-sheet",
                       "vary": {"sheet.rotation_deg": [0.0, 20.0, 0.0],
                                "board.rotation_deg": [0.0, 20.0, 0.0],
                                "lighting.ambient": 0.5, "seed": 9}})
    assert rig.scene.object("sheet").rotation_deg == (0.0, 20.0, 0.0)
    assert rig.scene.ambient == 0.5 and rig.scene.seed == 9
    assert rig.identity()["vary"]["lighting.ambient"] == 0.5
    moved = VirtualRig("resolution-target", vary={"panel.stage.depth_at_reference_mm": 230.0,
                                                  "mount.stage.depth_at_reference_mm": 231.5})
    truth = moved.ground_truth()
    assert np.median(truth.depth_mm[truth.mask("panel")]) == pytest.approx(230.0, abs=0.05)
    assert load_scene("cards").object("card-8").rotation_deg == (0.0, 0.0, 0.0)  # file intact


@pytest.mark.parametrize("vary, match", [
    ({"nothing.center_mm": [0, 0, 1]}, "vary key"),
    ({"sheet": 1}, "vary key"),
    ({"sheet.colour": "red"}, "unknown key"),
    ({"sheet.size_mm": [10, -1]}, "> 0 mm"),
])
def test_bad_variations_are_rejected(vary, match):
    with pytest.raises(CameraError, match=match):
        load_scene("inclined-sheet", vary=vary)


def test_natural_print_has_equal_power_per_octave():
    # amplitude falling as 1/f: the variance in each octave band of spatial frequency is about
    # the same (a chessboard puts it in a few harmonics, "noise" in two scales)
    from inspection.cameras.virtual import textures

    img = textures.natural((12.0, 12.0), texel_mm=0.02, rng=np.random.default_rng(4),
                           finest_mm=0.1, octaves=5)
    assert img.shape == (600, 600) and img.dtype == np.float32
    assert abs(float(img.mean()) - 0.5) < 0.02 and 0.12 < float(img.std()) < 0.18
    power = np.abs(np.fft.fft2(img - img.mean())) ** 2
    f = np.hypot(*np.meshgrid(np.fft.fftfreq(600), np.fft.fftfreq(600), indexing="ij")) / 0.02
    # bands between the coarsest and the finest scale (cycles/mm), one octave each
    bands = [float(power[(f >= lo) & (f < 2 * lo)].sum()) for lo in (0.25, 0.5, 1.0, 2.0)]
    assert max(bands) / min(bands) < 3.0, bands
    scene = load_scene("resolution-target", vary={"panel.texture": {
        "kind": "natural", "texel_mm": 0.05}})
    assert scene.objects[0].texture["kind"] == "natural"
