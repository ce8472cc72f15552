"""The camera's image (issue 14): the camera model against OpenCV (cv2.projectPoints, cv2.undistortPoints: THE
reference), the calibration file as OpenCV's own FileStorage writes it, the detection lines, [camera] and
[tracking], and the tracker on the live loop — every loop test on a manual clock, exact; the world direction of a
pixel from scipy's Rotation, never from the code under test."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from _backends import BACKENDS, make_bus
from scipy.spatial.transform import Rotation

from pantilt.config import RigConfig, default_config, parse_config
from pantilt.controller import PanTiltController
from pantilt.errors import ConfigError, InputError
from pantilt.targets import DirectionTarget, JointsTarget, PointTarget, parse_stream_line
from pantilt.vision import Detection, Intrinsics, read_calibration_yaml
from pantilt.vision.intrinsics import parse_calibration_yaml
from pantilt.vision.tracker import Tracker, kalata_beta

DEG = math.pi / 180.0
both = pytest.mark.parametrize("backend", BACKENDS)

# A 720p camera with strong barrel distortion and some tangential (a wide-angle webcam's calibration), and a
# mild pincushion one: the model over the whole image, corners included.
BARREL = Intrinsics(1280, 720, 900.0, 905.0, 645.3, 352.1, (-0.28, 0.09, 0.0012, -0.0008, -0.012))
PINCUSHION = Intrinsics(640, 480, 520.0, 518.0, 318.0, 243.5, (0.08, -0.02, -0.0005, 0.0007, 0.004))
CAMERAS = pytest.mark.parametrize("cam", [BARREL, PINCUSHION], ids=["barrel", "pincushion"])


def k_matrix(cam: Intrinsics) -> np.ndarray:
    return np.array([[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]])


def grid(cam: Intrinsics, n: int = 33) -> np.ndarray:
    """Pixels over the whole image, its outermost edges (−½ and size − ½) included."""
    us, vs = np.meshgrid(np.linspace(-0.5, cam.width - 0.5, n), np.linspace(-0.5, cam.height - 0.5, n))
    return np.stack([us.ravel(), vs.ravel()], -1)


def cv_project(cam: Intrinsics, optical: np.ndarray) -> np.ndarray:
    """Points of the optical frame (z forward, x right, y down) → pixels, by OpenCV."""
    pixels, _ = cv2.projectPoints(optical.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k_matrix(cam),
                                  np.array(cam.distortion))
    return pixels.reshape(-1, 2)


# --------------------------------------------------------------------------- the camera model against OpenCV


@CAMERAS
def test_pixel_to_ray_to_pixel_agrees_with_cv2_project_points_over_the_whole_image(cam: Intrinsics) -> None:
    pixels = grid(cam)
    rays = np.array([cam.ray(u, v) for u, v in pixels])  # camera body frame: x forward, y left, z up
    optical = np.stack([-rays[:, 1], -rays[:, 2], rays[:, 0]], -1)  # (1, −x, −y) back to (x, y, 1)
    back = cv_project(cam, optical)
    assert np.abs(back - pixels).max() < 1e-6
    ours = np.array([cam.pixel(tuple(r)) for r in rays])
    assert np.abs(ours - pixels).max() < 1e-6


@CAMERAS
def test_undistortion_agrees_with_cv2_undistort_points_to_a_hundredth_of_a_pixel(cam: Intrinsics) -> None:
    pixels = grid(cam)
    ours = np.array([cam.normalize(u, v) for u, v in pixels])
    converged = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    ref = cv2.undistortPoints(pixels.reshape(-1, 1, 2), k_matrix(cam), np.array(cam.distortion), None, None,
                              criteria=converged).reshape(-1, 2)
    assert np.abs((ours - ref) * [cam.fx, cam.fy]).max() < 0.01
    assert np.abs((ours - ref) * [cam.fx, cam.fy]).max() < 1e-6  # in fact to the float's noise


def test_opencv_default_five_steps_are_not_converged_at_the_corners_but_ours_are() -> None:
    # Why the reference above is asked to converge: its default stops after five fixed-point steps.
    corner = np.array([[-0.5, -0.5]])
    default = cv2.undistortPoints(corner.reshape(-1, 1, 2), k_matrix(BARREL), np.array(BARREL.distortion))
    x, y = BARREL.normalize(-0.5, -0.5)
    reprojected = cv_project(BARREL, np.array([[x, y, 1.0]]))
    assert np.abs(reprojected - corner).max() < 1e-6
    assert abs(default.ravel()[0] - x) * BARREL.fx > 0.1


def test_the_ray_follows_the_conventions_centre_forward_right_is_minus_y_down_is_minus_z() -> None:
    cam = Intrinsics(641, 481, 500.0, 500.0, 320.0, 240.0)
    assert cam.ray(320.0, 240.0) == pytest.approx((1.0, 0.0, 0.0))
    _, y, z = cam.ray(620.0, 240.0)
    assert y < 0 and z == pytest.approx(0.0)  # u to the right: the camera's right is −y
    _, y, z = cam.ray(320.0, 400.0)
    assert z < 0 and y == pytest.approx(0.0)  # v down: −z
    # 45° to the right: x = 1 at u = cx + fx
    wide = Intrinsics(1281, 481, 320.0, 320.0, 320.0, 240.0)
    assert wide.ray(640.0, 240.0) == pytest.approx((1 / math.sqrt(2.0), -1 / math.sqrt(2.0), 0.0))
    with pytest.raises(InputError, match=r"outside the 641×481 image"):
        cam.ray(820.0, 240.0)


def test_from_hfov_is_centred_square_and_spans_the_field_edge_to_edge() -> None:
    cam = Intrinsics.from_hfov(1280, 720, 70 * DEG)
    assert (cam.cx, cam.cy) == (639.5, 359.5) and cam.fx == cam.fy
    # the left edge of the image (u = −½) is 35° off the axis
    x, _ = cam.normalize(-0.5, 359.5)
    assert math.degrees(math.atan(-x)) == pytest.approx(35.0, abs=1e-9)
    assert math.degrees(cam.hfov) == pytest.approx(70.0, abs=1e-9)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        ((0, 480, 500.0, 500.0, 0.0, 240.0), "width"),
        ((640, 480, -5.0, 500.0, 320.0, 240.0), "focal length fx must be > 0"),
        ((640, 480, 500.0, 500.0, 700.0, 240.0), "principal point cx"),
        ((640, 480, 500.0, 500.0, 320.0, math.nan), "principal point cy"),
        ((640, 480, 300.0, 300.0, 320.0, 240.0, (-0.6, 0.0, 0.0, 0.0, 0.0)), "folds|turns back"),
        ((640, 480, 300.0, 300.0, 320.0, 240.0, (0.0, 0.0, 0.0)), "5 numbers"),
    ],
)
def test_bad_intrinsics_are_refused_naming_what(args: tuple[Any, ...], words: str) -> None:
    with pytest.raises(InputError, match=words):
        Intrinsics(*args)


# --------------------------------------------------------------------------- the calibration file


def test_the_calibration_yaml_opencv_filestorage_writes_is_read_as_opencv_wrote_it(tmp_path: Path) -> None:
    path = tmp_path / "calib.yaml"
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    storage.write("image_width", BARREL.width)
    storage.write("image_height", BARREL.height)
    storage.write("camera_matrix", k_matrix(BARREL))
    storage.write("distortion_coefficients", np.array([BARREL.distortion]))
    storage.release()
    assert "!!opencv-matrix" in path.read_text()
    assert read_calibration_yaml(path) == BARREL


ROS_OST = """\
image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [520.0, 0.000000, 318.0, 0.000000, 518.0, 243.5,
         0.000000, 0.000000, 1.000000]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.08, -0.02, -0.0005, 0.0007, 0.004]   # k1 k2 p1 p2 k3
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [520.0, 0.0, 318.0, 0.0, 0.0, 518.0, 243.5, 0.0, 0.0, 0.0, 1.0, 0.0]
"""


def test_the_ros_camera_calibration_ost_yaml_is_read(tmp_path: Path) -> None:
    path = tmp_path / "ost.yaml"
    path.write_text(ROS_OST)
    assert read_calibration_yaml(path) == PINCUSHION
    assert parse_calibration_yaml(ROS_OST)["camera_name"] == "narrow_stereo"


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (("distortion_model: plumb_bob", "distortion_model: equidistant"), "equidistant.*not supported"),
        (("image_width: 640\n", ""), "image_width must be a whole number"),
        (
            ("data: [0.08, -0.02, -0.0005, 0.0007, 0.004]", "data: [0.08, -0.02]"),
            "distortion_coefficients must have 4 or 5",
        ),
        (("518.0, 243.5,", "518.0, .nan,"), r"camera_matrix data\[5\] must be a finite number"),
        (("camera_name: narrow_stereo", "- camera_name"), "line 3: expected 'key: value'"),
    ],
)
def test_a_bad_calibration_file_is_refused_naming_the_file_and_key(
    tmp_path: Path, edit: tuple[str, str], words: str
) -> None:
    path = tmp_path / "ost.yaml"
    assert edit[0] in ROS_OST
    path.write_text(ROS_OST.replace(edit[0], edit[1]))
    with pytest.raises(InputError, match=words) as info:
        read_calibration_yaml(path)
    assert str(path) in str(info.value)


# --------------------------------------------------------------------------- [camera] and [tracking]


def rig_config(camera: dict[str, Any] | None = None, tracking: dict[str, Any] | None = None,
               source: str = "<test>") -> RigConfig:
    tree = default_config().to_data()
    if camera is not None:  # in place of the built-in rig's camera (its offset kept)
        tree["camera"] = {"offset_m": tree["camera"]["offset_m"], **camera}
    if tracking is not None:
        tree["tracking"] = tracking
    return parse_config(tree, source=source)


def test_the_camera_is_given_as_intrinsics_as_a_field_of_view_or_as_a_calibration_file(tmp_path: Path) -> None:
    keys = {"width_px": 1280, "height_px": 720, "fx_px": 900.0, "fy_px": 905.0, "cx_px": 645.3, "cy_px": 352.1,
            "distortion": list(BARREL.distortion)}
    config = rig_config(keys)
    assert config.camera is not None and config.camera.intrinsics == BARREL
    assert parse_config(config.to_data(), source="<again>").camera == config.camera  # round trip
    assert rig_config({"width_px": 1280, "height_px": 720, "hfov_deg": 70.0}).camera.intrinsics == (  # type: ignore[union-attr]
        Intrinsics.from_hfov(1280, 720, 70 * DEG)
    )
    (tmp_path / "cams").mkdir()
    (tmp_path / "cams" / "ost.yaml").write_text(ROS_OST)
    # relative to the config's directory, not to where pantilt runs
    config = rig_config({"intrinsics_file": "cams/ost.yaml"}, source=str(tmp_path / "rig.toml"))
    assert config.camera is not None and config.camera.intrinsics == PINCUSHION
    builtin = default_config().camera  # the built-in rig's: 720p, 70° across
    assert builtin is not None and builtin.intrinsics == Intrinsics.from_hfov(1280, 720, 70 * DEG)
    assert rig_config({}).camera is None  # no intrinsics: no camera model (pixel lines are refused)


@pytest.mark.parametrize(
    ("camera", "key", "words"),
    [
        (
            {"width_px": 640, "height_px": 480, "fx_px": 500.0, "fy_px": 500.0, "cx_px": 320.0},
            "camera.cy_px",
            "missing",
        ),
        ({"width_px": 640.5, "height_px": 480, "hfov_deg": 60.0}, "camera.width_px", "an integer"),
        ({"width_px": 640, "height_px": 480, "hfov_deg": 190.0}, "camera.hfov_deg", "field of view"),
        ({"width_px": 640, "height_px": 480, "hfov_deg": 60.0, "fx_px": 500.0}, "camera.fx_px", "not both"),
        ({"width_px": 640, "height_px": 480, "fx_px": 0.0, "fy_px": 500.0, "cx_px": 320.0, "cy_px": 240.0},
         "camera.fx_px", "focal length"),
        ({"width_px": 640, "height_px": 480, "fx_px": 500.0, "fy_px": 500.0, "cx_px": 900.0, "cy_px": 240.0},
         "camera.cx_px", "outside the image"),
        ({"width_px": 640, "height_px": 480, "fx_px": 300.0, "fy_px": 300.0, "cx_px": 320.0, "cy_px": 240.0,
          "distortion": [-0.6, 0, 0, 0, 0]}, "camera.distortion", "whole image"),
        ({"width_px": 640, "height_px": 480, "fx_px": 300.0, "fy_px": 300.0, "cx_px": 320.0, "cy_px": 240.0,
          "distortion": [0.1, 0]}, "camera.distortion", "array of 5"),
        ({"intrinsics_file": "nowhere.yaml"}, "camera.intrinsics_file", "cannot read"),
        ({"intrinsics_file": "x.yaml", "width_px": 640}, "camera.width_px", "not both"),
        ({"focal_px": 3}, "camera.focal_px", "unknown key"),
    ],
)
def test_a_bad_camera_table_is_refused_naming_the_key(camera: dict[str, Any], key: str, words: str) -> None:
    with pytest.raises(ConfigError, match=words) as info:
        rig_config(camera)
    assert key in str(info.value)


def test_tracking_defaults_and_on_lost_takes_hold_or_a_preset() -> None:
    config = rig_config()
    assert (config.tracking.lost_after_s, config.tracking.hold_s, config.tracking.on_lost) == (0.5, 2.0, "hold")
    config = rig_config(tracking={"lost_after_s": 0.3, "hold_s": 1.0, "on_lost": "home"})
    assert config.tracking.on_lost == "home"
    assert parse_config(config.to_data(), source="<again>").tracking == config.tracking
    for table, key, words in (
        ({"on_lost": "hmoe"}, "tracking.on_lost", "did you mean 'home'"),
        ({"lost_after_s": 0}, "tracking.lost_after_s", "greater than 0"),
        ({"hold_s": -1}, "tracking.hold_s", "from 0"),
        ({"hold": 1}, "tracking.hold", "unknown key"),
    ):
        with pytest.raises(ConfigError, match=words) as info:
            rig_config(tracking=table)
        assert key in str(info.value)


# --------------------------------------------------------------------------- detection lines


CAM = Intrinsics.from_hfov(1280, 720, 70 * DEG)


def test_pixel_and_bbox_lines_go_through_the_one_stream_parser() -> None:
    d = parse_stream_line('{"pixel": [100, 200], "t": 3.5, "id": "ball", "range_m": 4}', camera=CAM)
    assert isinstance(d, Detection)
    assert (d.pixel, d.t, d.id, d.range_m, d.lost) == ((100.0, 200.0), 3.5, "ball", 4.0, False)
    box = parse_stream_line('{"bbox": [100, 200, 50, 80], "age_s": 0.1}', camera=CAM)
    assert isinstance(box, Detection) and box.pixel == (124.5, 239.5)  # OpenCV's rectangle: x + (w − 1)/2
    assert box.capture_time(10.0) == pytest.approx(9.9)
    face = parse_stream_line('{"bbox": [100, 200, 50, 80], "anchor": [0.5, 0.0]}', camera=CAM)
    assert isinstance(face, Detection) and face.pixel == (124.5, 199.5)  # the box's top edge
    lost = parse_stream_line('{"lost": true, "id": 7}', camera=None)
    assert isinstance(lost, Detection) and lost.lost and lost.pixel is None and lost.id == 7
    assert isinstance(parse_stream_line('{"dir": [1, 0, 0]}', camera=CAM), DirectionTarget)  # targets still


@pytest.mark.parametrize(
    ("line", "words"),
    [
        ('{"pixel": [3000, 200]}', r'"pixel" \(3000, 200\) is outside the 1280×720 image'),
        ('{"pixel": [-100, 200]}', r'"pixel" \(-100, 200\) is outside'),
        ('{"bbox": [10, 10, -5, 20]}', r'"bbox" must have a width and a height > 0'),
        ('{"bbox": [10, 10, 0, 20]}', r'"bbox" must have a width'),
        ('{"pixel": [NaN, 200]}', r'"pixel"\[0\]'),
        ('{"pixel": [100, Infinity]}', r'"pixel"\[1\]'),
        ('{"pixel": [100]}', r'"pixel" must be a list of 2 numbers'),
        ('{"pixel": [100, true]}', r'"pixel"\[1\] must be a number'),
        ('{"pixel": [100, 200], "age_s": -0.1}', r'"age_s" must be >= 0'),
        ('{"pixel": [100, 200], "t": 1, "age_s": 0.1}', r'"t" or as "age_s", not both'),
        ('{"pixel": [100, 200], "range_m": 0}', r'"range_m" must be a distance'),
        ('{"pixel": [100, 200], "anchor": [0.5, 0.5]}', r'"anchor" goes with "bbox"'),
        ('{"bbox": [10, 10, 5, 5], "anchor": [1.5, 0.5]}', r'"anchor" must be fractions'),
        ('{"pixel": [100, 200], "bbox": [1, 1, 2, 2]}', r"more than one detection form"),
        ('{"pixel": [100, 200], "quat": [1, 0, 0, 0]}', r'unknown key "quat" in a detection line'),
        ('{"pixel": [100, 200], "id": [1]}', r'"id" must be a string or an integer'),
        ('{"lost": false}', r"lost takes true"),
    ],
)
def test_every_bad_detection_line_is_refused_naming_it(line: str, words: str) -> None:
    with pytest.raises(InputError, match=words):
        parse_stream_line(line, camera=CAM)


def test_a_pixel_line_without_a_camera_says_to_add_one() -> None:
    with pytest.raises(InputError, match=r"needs the camera's intrinsics: add a \[camera\] table"):
        parse_stream_line('{"pixel": [100, 200]}', camera=None)


# --------------------------------------------------------------------------- the tracker on the live loop


def camera_rotation(pan: float, tilt: float) -> Rotation:
    """The camera's world orientation at (pan, tilt) on an upright mount, from scipy: qz(pan) ⊗ qy(−tilt)."""
    return Rotation.from_euler("ZY", [pan, -tilt])


def seen_pixel(cam: Intrinsics, pan: float, tilt: float, direction: np.ndarray) -> tuple[float, float]:
    """Where a world direction is in the image with the rig at (pan, tilt): scipy, then OpenCV's projection."""
    body = camera_rotation(pan, tilt).inv().apply(direction)
    optical = np.array([[-body[1], -body[2], body[0]]])
    u, v = cv_project(cam, optical)[0]
    return float(u), float(v)


def boresight(pan: float, tilt: float) -> np.ndarray:
    return camera_rotation(pan, tilt).apply([1.0, 0.0, 0.0])


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    return math.atan2(float(np.linalg.norm(np.cross(a, b))), float(np.dot(a, b)))


def make_rig(backend: str) -> tuple[PanTiltController, Any]:
    bus = make_bus(backend)
    rig = PanTiltController(rig_config(), bus=bus, clock=bus.clock)
    rig.connect()
    return rig, bus


def true_joints(rig: PanTiltController, bus: Any) -> tuple[float, float]:
    """The servos' own positions (the emulator's), in radians: the truth, not the controller's reading."""
    out = []
    for servo_id, joint in ((1, rig.config.pan.joint()), (2, rig.config.tilt.joint())):
        servo = bus.servo(servo_id)
        servo.update()
        out.append(joint.to_radians(servo.value("Present Position")))
    return out[0], out[1]


@both
def test_one_detection_at_the_image_edge_with_the_camera_tilted_60_ends_on_it_without_overshoot(backend: str) -> None:
    rig, bus = make_rig(backend)
    rig.move_to(JointsTarget(0.0, 60 * DEG), wait=True)
    rig.run_for(0.2)  # the pose history
    pan0, tilt0 = true_joints(rig, bus)
    # A still object seen at the right edge of the image, half-way down: where is it really?
    u, v = CAM.width - 1.0, CAM.cy
    body = np.array(CAM.ray(u, v))
    # its world direction from scipy (the ray's construction (1, −x, −y) checked against cv2 above)
    truth = camera_rotation(pan0, tilt0).apply(body)
    assert seen_pixel(CAM, pan0, tilt0, truth) == pytest.approx((u, v), abs=1e-6)
    tracker = Tracker(rig.geometry, CAM, rig.pose_at)
    observation = tracker.observe(Detection((u, v)), rig.clock.now())
    assert observation.followed and observation.kind == "dir"
    assert np.asarray(observation.vector) == pytest.approx(truth, abs=1e-9)
    rig.set_path(tracker)
    approach = []
    for _ in range(150):  # 3 s at 50 Hz
        rig.run_for(rig.loop.period)
        approach.append(angle_between(boresight(*true_joints(rig, bus)), truth))
    assert approach[-1] < 0.1 * DEG  # ends on it
    assert min(approach) > approach[-1] - 0.02 * DEG  # no overshoot: it never came closer and went back out
    pan, tilt = true_joints(rig, bus)
    assert pan < pan0 and tilt < tilt0  # to the right and lower, as the sphere says
    # the per-axis approach of the pixel-PID trackers: pan by atan(x), tilt by atan(y), independently
    x, y = CAM.normalize(u, v)
    per_axis = boresight(pan0 - math.atan(x), tilt0 - math.atan(y))
    assert angle_between(per_axis, truth) > 10 * DEG  # off by tens of degrees there
    rig.close()


def test_a_detection_with_range_is_aimed_at_as_the_world_point_parallax_included() -> None:
    rig, _ = make_rig("mock")
    rig.run_for(0.1)
    tracker = Tracker(rig.geometry, CAM, rig.pose_at)
    u, v = 900.0, 200.0
    tracker.observe(Detection((u, v), range_m=2.0), rig.clock.now())
    target = tracker(rig.clock.now())
    assert isinstance(target, PointTarget)
    pose = rig.pose_at(rig.clock.now())
    centre = rig.geometry.optical_centre(pose.pan, pose.tilt)  # 3 cm ahead, 2 cm above the axes
    ray = camera_rotation(pose.pan, pose.tilt).apply(np.array(CAM.ray(u, v)))
    assert np.asarray(target.point) == pytest.approx(centre + 2.0 * ray, abs=1e-9)
    rig.close()


def crossing(rig: PanTiltController, bus: Any, tracker: Tracker, seconds: float, *, fps: float = 15.0,
             latency: float = 0.1, rate_dps: float = 20.0, noise_px: float = 1.0,
             seed: int = 1) -> list[float]:
    """A synthetic camera on the emulated rig: an object crossing at ``rate_dps`` (azimuth, 5° up), a frame every
    1/fps seen through the servos' true positions at that instant (scipy + OpenCV), with Gaussian pixel noise,
    delivered ``latency`` later. The pointing error (rad) of every cycle after the first second."""
    rng = np.random.default_rng(seed)
    clock, loop = rig.clock, rig.loop
    start = clock.now()

    def truth(t: float) -> np.ndarray:
        az, el = -20 * DEG + rate_dps * DEG * (t - start), 5 * DEG
        return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])

    pan, tilt = true_joints(rig, bus)
    u, v = seen_pixel(CAM, pan, tilt, truth(start))
    tracker.observe(Detection((u, v)), clock.now())
    rig.set_path(tracker)
    frames: list[tuple[float, tuple[float, float]]] = []  # (delivery time, capture time, pixel)
    pending: list[tuple[float, float, tuple[float, float]]] = []
    next_frame = start + 1.0 / fps
    errors = []
    loop.begin()
    while clock.now() < start + seconds:
        cycle = loop.cycle()
        assert cycle.error is None, cycle.error
        end = cycle.time + loop.period
        while True:  # the camera's events within this period, in order
            due = min([next_frame] + [p[0] for p in pending])
            if due > end:
                break
            clock.sleep(due - clock.now())
            if due == next_frame:
                pan, tilt = true_joints(rig, bus)
                px = seen_pixel(CAM, pan, tilt, truth(due))
                noisy = (px[0] + rng.normal(0, noise_px), px[1] + rng.normal(0, noise_px))
                if CAM.contains(*noisy):
                    pending.append((due + latency, due, noisy))
                next_frame += 1.0 / fps
            else:
                _, capture, pixel = pending.pop(0)
                tracker.observe(Detection(pixel, t=capture), clock.now())
                frames.append((capture, pixel))
        clock.sleep(end - clock.now())
        if clock.now() - start > 1.0:
            errors.append(angle_between(boresight(*true_joints(rig, bus)), truth(clock.now())))
    return errors


def rms(values: list[float]) -> float:
    return math.sqrt(sum(v * v for v in values) / len(values))


def test_prediction_follows_a_crossing_object_closer_than_the_last_detection_does() -> None:
    # The scene (20 °/s, 15 fps, 100 ms latency, 1 px noise) on a manual clock: exact and deterministic.
    results = {}
    for predict in (True, False):
        rig, bus = make_rig("mock")
        rig.run_for(0.1)
        tracker = Tracker(rig.geometry, CAM, rig.pose_at, predict=predict, lead_s=rig.loop.period)
        results[predict] = rms(crossing(rig, bus, tracker, 4.0))
        rig.close()
    # without a model of time the rig trails by the latency and the frame interval: about 20°/s × 0.13 s
    assert results[False] > 1.5 * DEG
    assert results[True] < 0.25 * DEG
    assert results[True] < results[False] / 3


def test_lost_holds_then_on_lost_takes_the_preset_and_a_new_detection_starts_afresh() -> None:
    rig, bus = make_rig("mock")
    rig.run_for(0.1)
    home = rig.config.presets["up"].target
    tracker = Tracker(rig.geometry, CAM, rig.pose_at, lost_after_s=0.5, hold_s=1.0, on_lost=home, lead_s=0.04)
    now = rig.clock.now()
    tracker.observe(Detection((800.0, 360.0)), now)
    rig.run_for(0.2)
    tracker.observe(Detection((780.0, 360.0)), rig.clock.now())  # moving: a velocity
    seen = rig.clock.now()
    assert tracker.state(seen) == "tracking"
    frozen = tracker(seen + 0.5)  # the moment it is lost
    assert tracker.state(seen + 0.5) == "holding"
    assert tracker(seen + 0.9) == frozen  # held: the prediction stopped at the loss
    assert tracker.state(seen + 1.5) == "lost" and tracker(seen + 1.5) is home
    rig.set_path(tracker)
    rig.run_for(3.0)
    pan, tilt = true_joints(rig, bus)
    assert (pan, tilt) == pytest.approx((0.0, 60 * DEG), abs=0.1 * DEG)  # at the preset "up"
    # a new detection: tracking again, from that one alone (no velocity left from before)
    now = rig.clock.now()
    tracker.observe(Detection((CAM.cx, CAM.cy)), now)
    assert tracker.state(now) == "tracking"
    assert np.asarray(tracker.estimate(now + 1.0)) == pytest.approx(boresight(pan, tilt), abs=1e-3)
    rig.close()


def test_a_lost_line_holds_at_once() -> None:
    rig, _ = make_rig("mock")
    rig.run_for(0.1)
    tracker = Tracker(rig.geometry, CAM, rig.pose_at, lost_after_s=5.0, hold_s=1.0)
    tracker.observe(Detection((700.0, 360.0)), rig.clock.now())
    rig.run_for(0.1)
    tracker.observe(Detection((690.0, 360.0)), rig.clock.now())
    now = rig.clock.now()
    tracker.observe(Detection(None, lost=True), now)
    assert tracker.state(now) == "holding"
    assert tracker(now + 0.5) == tracker(now)  # no prediction while held
    assert tracker.state(now + 1.0) == "lost" and tracker(now + 1.0) == tracker(now)  # on_lost None: hold
    rig.close()


def test_one_object_is_followed_by_its_id_until_it_is_lost() -> None:
    rig, _ = make_rig("mock")
    rig.run_for(0.1)
    tracker = Tracker(rig.geometry, CAM, rig.pose_at, lost_after_s=0.3)
    now = rig.clock.now()
    assert tracker.observe(Detection((700.0, 360.0), id="a"), now).followed
    other = tracker.observe(Detection((100.0, 100.0), id="b"), now)
    assert not other.followed and other.id == "a"
    assert tracker.observe(Detection(None, lost=True, id="b"), now).followed is False
    assert tracker.state(now) == "tracking"  # another object's loss is not ours
    rig.run_for(0.5)
    later = rig.clock.now()
    assert tracker.state(later) != "tracking"
    assert tracker.observe(Detection((100.0, 100.0), id="b"), later).followed  # ours was lost: b now
    assert tracker.followed_id == "b"
    rig.close()


def test_capture_times_in_the_future_out_of_order_or_older_than_the_history_are_refused() -> None:
    rig, _ = make_rig("mock")
    rig.run_for(0.5)
    tracker = Tracker(rig.geometry, CAM, rig.pose_at, lost_after_s=0.4)
    now = rig.clock.now()
    with pytest.raises(InputError, match=r'"t": the capture time .* is in the future'):
        tracker.observe(Detection((640.0, 360.0), t=now + 0.5), now)
    with pytest.raises(InputError, match=r'"t": .* is older than the pose history'):
        tracker.observe(Detection((640.0, 360.0), t=now - 60.0), now)
    assert tracker.state(now) == "waiting"  # nothing taken
    stale = tracker.observe(Detection((640.0, 360.0), age_s=0.45), now)  # older than lost_after_s (0.4 s)
    assert not stale.followed and stale.state == "waiting"
    tracker.observe(Detection((640.0, 360.0), age_s=0.05), now)
    with pytest.raises(InputError, match=r'"age_s": .* before the last detection'):
        tracker.observe(Detection((640.0, 360.0), age_s=0.2), now)
    rig.close()


def test_the_gains_follow_kalata_and_bad_settings_are_refused() -> None:
    assert kalata_beta(0.5) == pytest.approx(3.0 - 4.0 * math.sqrt(0.5))
    geometry = default_config().geometry()
    for kwargs, words in (({"alpha": 0.0}, "alpha"), ({"lost_after_s": -1.0}, "lost_after_s"),
                          ({"beta": 2.5}, "beta"), ({"lead_s": math.nan}, "lead_s")):
        with pytest.raises(InputError, match=words):
            Tracker(geometry, CAM, lambda t: None, **kwargs)  # type: ignore[arg-type,return-value]
    with pytest.raises(InputError, match="no detection yet"):
        Tracker(geometry, CAM, lambda t: None)(0.0)  # type: ignore[arg-type,return-value]


# --------------------------------------------------------------------------- the CLI: solve --pixel, track

ROOT = Path(__file__).resolve().parents[1]
F_BUILTIN = 640.0 / math.tan(35 * DEG)  # the built-in rig's camera: 1280 × 720, 70° across, centred


def pantilt(*args: str | Path, stdin: str | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pantilt", *map(str, args)], input=stdin, capture_output=True,
                          text=True, timeout=60, cwd=ROOT)


def expected_joints(u: float, v: float, pan: float, tilt: float) -> tuple[float, float]:
    """Joint angles (deg) that look along the built-in camera's pixel (u, v) seen at (pan, tilt), from scipy."""
    x, y = (u - 639.5) / F_BUILTIN, (v - 359.5) / F_BUILTIN
    world = camera_rotation(pan * DEG, tilt * DEG).apply(np.array([1.0, -x, -y]) / math.sqrt(1 + x * x + y * y))
    return math.degrees(math.atan2(world[1], world[0])), math.degrees(math.asin(world[2]))


def test_solve_pixel_seen_at_gives_the_joint_angles_that_look_at_it() -> None:
    done = pantilt("solve", "--pixel", "1279", "360", "--seen-at", "0", "60", "--json")
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert (result["pan_deg"], result["tilt_deg"]) == pytest.approx(expected_joints(1279, 360, 0, 60), abs=1e-9)
    assert len(result["seen_dir"]) == 3
    lines = "\n".join([
        '{"pixel": [200, 100], "seen_at_deg": [30, -10]}',
        '{"pixel": [200, 100]}',
        '{"bbox": [190, 90, 21, 21], "seen_at_deg": [30, -10]}',
        '{"pixel": [200, 9000], "seen_at_deg": [30, -10]}',
        '{"pixel": [200, 100], "seen_at_deg": [30, -10], "range_m": 5}',
    ])
    done = pantilt("solve", "--stdin", stdin=lines + "\n")
    assert done.returncode == 1
    answers = [json.loads(line) for line in done.stdout.splitlines()]
    assert [a["line"] for a in answers] == [1, 2, 3, 4, 5]
    assert (answers[0]["pan_deg"], answers[0]["tilt_deg"]) == pytest.approx(expected_joints(200, 100, 30, -10))
    assert "seen_at_deg" in answers[1]["error"]
    assert answers[2]["pan_deg"] == pytest.approx(answers[0]["pan_deg"])  # the box's centre is that pixel
    assert '"pixel" (200, 9000) is outside' in answers[3]["error"]
    assert len(answers[4]["seen_point"]) == 3
    done = pantilt("solve", "--pixel", "100", "100")
    assert done.returncode == 2 and "--pixel and --seen-at go together" in done.stderr


def test_track_follows_pixel_and_bbox_lines_and_answers_bad_ones_with_error_lines(tmp_path: Path) -> None:
    text = (ROOT / "config" / "sim.toml").read_text(encoding="utf-8")
    text = text.replace("timing=wire", "timing=instant&clock=manual")  # exact: the manual clock steps the loop
    config = tmp_path / "rig.toml"
    config.write_text(text, encoding="utf-8")
    lines = "\n".join([
        '{"pixel": [1000, 360], "age_s": 0}',
        '{"pixel": [5000, 360]}',
        '{"bbox": [10, 10, -5, 20]}',
        '{"pixel": [1000, 360], "t": 1000000}',
        '{"bbox": [900, 300, 201, 121], "id": 3}',
        '{"pan_deg": 5, "tilt_deg": 0}',
    ])
    done = pantilt("track", "--config", config, "--json", stdin=lines + "\n")
    assert done.returncode == 1, done.stderr
    answers = [json.loads(line) for line in done.stdout.splitlines()]
    assert [a["line"] for a in answers] == [1, 2, 3, 4, 5, 6]
    first, outside, box, future, second, joints = answers
    assert (first["target_pan_deg"], first["target_tilt_deg"]) == pytest.approx(expected_joints(1000, 360, 0, 0))
    assert first["tracking"] == "tracking" and first["followed"] is True and len(first["seen_dir"]) == 3
    assert "outside the 1280×720 image" in outside["error"]
    assert '"bbox" must have a width' in box["error"]
    assert "in the future" in future["error"]
    assert second["id"] == 3 and second["tracking"] == "tracking"
    assert second["target_pan_deg"] == pytest.approx(first["target_pan_deg"], abs=1.0)  # the same object
    assert joints["target_pan_deg"] == pytest.approx(5.0) and "tracking" not in joints


# --------------------------------------------------------------------------- sim scripts: a synthetic camera


def follow_script(follow: dict[str, Any], config: RigConfig | None = None) -> Any:
    from pantilt.scenario import parse_script

    lines = [{"pan_deg": 0, "tilt_deg": 0}, {"follow": follow, "label": "a ball"}]
    return parse_script([(i, json.dumps(line)) for i, line in enumerate(lines, start=1)], config or rig_config())


def test_a_follow_step_tracks_an_object_the_synthetic_camera_sees_in_closed_loop() -> None:
    from pantilt.scenario import Runner, Sample

    rig, _ = make_rig("mock")
    samples: list[Sample] = []
    said: list[str] = []
    # a ball rolling across the room 3 m ahead at 1 m/s, seen at 15 fps, 100 ms late, 1 px noise, 10 % dropout
    script = follow_script({"points": [[0, 3, 2, 0.3], [4, 3, -2, 0.3]], "fps": 15, "latency_s": 0.1,
                            "noise_px": 1, "dropout": 0.1, "seed": 1})
    Runner(rig, on_sample=samples.append, say=said.append).run(script)
    followed = [s for s in samples if s.phase == "follow"]
    assert followed[-1].time_s - followed[0].time_s == pytest.approx(4.0, abs=0.05)
    # the trace's pointing error is against where the ball truly is (a point: from the optical centre)
    last = followed[-1]
    truth = np.array([3.0, -2.0, 0.3]) - rig.geometry.optical_centre(last.pan_deg * DEG, last.tilt_deg * DEG)
    assert angle_between(boresight(last.pan_deg * DEG, last.tilt_deg * DEG), truth) == pytest.approx(
        last.pointing_error_deg * DEG, abs=1e-6)
    settled = [s.pointing_error_deg for s in followed if s.time_s - followed[0].time_s > 1.0]
    assert max(settled) < 0.5  # following within half a degree once the filter has its velocity
    assert any("detections of 61 frames" in line for line in said)
    rig.close()


@pytest.mark.parametrize(
    ("follow", "words"),
    [
        ({"points": [[0, 3, 2, 0.3], [0, 3, -2, 0.3]]}, r"line 2: follow.points\[1\]: t_s must increase"),
        ({"points": [[0, 3, 2]]}, r"follow.points\[0\] must be \[t_s, x, y, z\]"),
        ({"dirs": [[0, 0, 0, 0]]}, "zero vector"),
        ({"points": [[0, 1, 0, 0]], "dirs": [[0, 1, 0, 0]]}, "one"),
        ({"points": [[0, 1, 0, 0]], "fps": 0}, "follow.fps must be within"),
        ({"points": [[0, 1, 0, 0]], "dropout": 1}, "follow.dropout must be within"),
        ({"points": [[0, 1, 0, 0]], "seed": 1.5}, "follow.seed must be an integer"),
        ({"points": [[0, 1, 0, 0]], "fsp": 15}, "unknown key 'fsp' in follow"),
        ([[0, 1, 0, 0]], "follow must be an object"),
    ],
)
def test_a_bad_follow_step_is_refused_naming_its_line_before_anything_moves(follow: Any, words: str) -> None:
    with pytest.raises(InputError, match=words):
        follow_script(follow)


def test_a_follow_step_needs_the_camera_and_stands_alone() -> None:
    from pantilt.scenario import parse_script

    with pytest.raises(InputError, match=r"line 2: follow needs the camera's intrinsics"):
        follow_script({"points": [[0, 1, 0, 0]]}, rig_config({}))
    line = json.dumps({"follow": {"points": [[0, 1, 0, 0]]}, "hold_s": 1})
    with pytest.raises(InputError, match="follow is a step of its own: 'hold_s'"):
        parse_script([(1, line)], rig_config())
    line = json.dumps({"follow": {"points": [[0, 1, 0, 0]]}, "pan_deg": 0, "tilt_deg": 0})
    with pytest.raises(InputError, match="starts at the object's first place: give no target"):
        parse_script([(1, line)], rig_config())


# --------------------------------------------------------------------------- the filter itself


class StillPose:
    """A rig that does not move: its pose at any time (the filter's tests need no loop)."""

    def __init__(self, pan: float = 0.0, tilt: float = 0.0) -> None:
        self.pan, self.tilt = pan, tilt

    def __call__(self, t: float) -> StillPose:
        return self


@pytest.mark.parametrize(
    ("elevation_deg", "aheads", "within_deg"), [(0.0, (0.0, 0.1, 0.3), 1e-6), (5.0, (0.0, 0.1), 0.02)]
)
def test_the_filter_locks_on_a_constant_turn_and_predicts_it(
    elevation_deg: float, aheads: tuple[float, ...], within_deg: float
) -> None:
    # An object turning about the vertical at 20 °/s, seen exactly at 15 fps by a still rig (the truth from scipy's
    # Rotation). On the horizon it moves on a great circle, the filter's constant velocity on the sphere: it locks
    # on exactly. Above the horizon it moves on a small circle (a turn, not a constant velocity): the filter trails
    # it by a bias growing with the prediction: at 5° up 0.004° now, 0.014° a latency and a period ahead (0.1 s:
    # below a servo tick, 0.088°), 0.05° 0.3 s ahead.
    geometry = default_config().geometry()
    tracker = Tracker(geometry, CAM, StillPose(), lost_after_s=1.0)
    rate = 20 * DEG

    def truth(t: float) -> np.ndarray:
        return Rotation.from_euler("ZY", [-25 * DEG + rate * t, -elevation_deg * DEG]).apply([1.0, 0.0, 0.0])

    for k in range(38):  # 2.5 s, from 25° right to 25° left
        t = k / 15.0
        u, v = seen_pixel(CAM, 0.0, 0.0, truth(t))
        tracker.observe(Detection((u, v), t=t), t)
    t = 37 / 15.0
    for ahead in aheads:
        assert angle_between(np.asarray(tracker.estimate(t + ahead)), truth(t + ahead)) < within_deg * DEG
    assert np.asarray(tracker(t).vector) == pytest.approx(tracker.estimate(t), abs=1e-15)  # type: ignore[union-attr]


def test_the_filter_with_a_range_tracks_a_point_moving_at_constant_velocity() -> None:
    geometry = default_config().geometry()
    tracker = Tracker(geometry, CAM, StillPose(), lost_after_s=1.0)
    start, velocity = np.array([4.0, 1.0, 0.5]), np.array([0.0, -1.0, 0.1])  # m, m/s
    centre = geometry.optical_centre(0.0, 0.0)  # the camera 3 cm ahead and 2 cm above the axes
    for k in range(45):
        t = k / 15.0
        point = start + velocity * t
        u, v = seen_pixel(CAM, 0.0, 0.0, point - centre)
        tracker.observe(Detection((u, v), t=t, range_m=float(np.linalg.norm(point - centre))), t)
    t = 44 / 15.0
    assert np.asarray(tracker.estimate(t + 0.2)) == pytest.approx(start + velocity * (t + 0.2), abs=1e-6)
    assert isinstance(tracker(t), PointTarget)


def test_without_prediction_the_target_is_the_last_frame_as_it_was_seen() -> None:
    geometry = default_config().geometry()
    tracker = Tracker(geometry, CAM, StillPose(), predict=False, lead_s=0.5)
    assert (tracker.alpha, tracker.beta, tracker.lead_s) == (1.0, 0.0, 0.0)
    tracker.observe(Detection((700.0, 300.0), t=0.0), 0.0)
    tracker.observe(Detection((760.0, 300.0), t=0.1), 0.1)
    seen = camera_rotation(0.0, 0.0).apply(np.array(CAM.ray(760.0, 300.0)))
    assert np.asarray(tracker.estimate(0.3)) == pytest.approx(seen, abs=1e-12)  # no velocity, no lead


def test_parse_target_says_a_detection_needs_the_stream_parser() -> None:
    from pantilt.targets import parse_target

    with pytest.raises(InputError, match=r"a detection \(pixel, bbox or lost\) is not a target by itself"):
        parse_target({"pixel": [1, 2]})


def test_a_follow_step_replays_a_recorded_detector_output_at_its_frame_times(tmp_path: Path) -> None:
    from pantilt.scenario import Runner, Sample

    # Frames recorded from a rig that stood at (0°, 0°) (seen_at_deg), 15 a second, of a still object at the
    # built-in camera's pixel (1000, 300): replayed, the rig turns to that object and stays on it.
    recorded = tmp_path / "detections.jsonl"
    recorded.write_text("\n".join(
        json.dumps({"pixel": [1000, 300], "t": 100.0 + k / 15, "seen_at_deg": [0, 0]}) for k in range(30)
    ) + "\n# the end\n")
    rig, bus = make_rig("mock")
    samples: list[Sample] = []
    said: list[str] = []
    script = follow_script({"replay": str(recorded), "latency_s": 0.05})
    Runner(rig, on_sample=samples.append, say=said.append).run(script)
    followed = [s for s in samples if s.phase == "follow"]
    # from the first delivery (0.05 s) to the last (29/15 + 0.05) and lost_after_s (0.5) more
    assert followed[-1].time_s - followed[0].time_s == pytest.approx(29 / 15 + 0.05 + 0.5, abs=0.03)
    assert any("30 detections of 30 frames" in line for line in said)
    pan, tilt = true_joints(rig, bus)
    assert (math.degrees(pan), math.degrees(tilt)) == pytest.approx(expected_joints(1000, 300, 0, 0), abs=0.1)
    rig.close()


def test_a_bad_replay_is_refused_naming_the_file_and_its_line(tmp_path: Path) -> None:
    recorded = tmp_path / "detections.jsonl"
    for text, words in (
        ('{"pixel": [1000, 300], "t": 1}\n{"pixel": [1000, 300]}\n', r"detections.jsonl line 2: .*capture time \"t\""),
        ('{"pixel": [1000, 300], "t": 1}\n{"pan_deg": 3, "tilt_deg": 0}\n', "line 2: a replay holds detections"),
        ('{"pixel": [1000, 300], "t": 2}\n{"pixel": [1000, 300], "t": 1}\n', r"line 2: \"t\" 1 is before"),
        ('{"pixel": [9000, 300], "t": 2}\n', r'line 1: "pixel" \(9000, 300\) is outside'),
        ("# nothing\n", "has no detection lines"),
    ):
        recorded.write_text(text)
        with pytest.raises(InputError, match=words):
            follow_script({"replay": str(recorded)})
    with pytest.raises(InputError, match="cannot read"):
        follow_script({"replay": str(tmp_path / "missing.jsonl")})
    with pytest.raises(InputError, match=r"follow\.fps is the synthetic camera's"):
        follow_script({"replay": str(recorded), "fps": 30})
