"""The virtual robot, the hand-eye scene, the pose line protocol and the torch-offset measurement."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from core.calib import pose_source as ps
from core.calib import robot_poses as rp
from core.calib.torch_offset import measure_torch_offset, predict_torch_offset, summarise_line
from core.camera import invert_T
from core.errors import CalibrationError, InputError
from core.sim.hand_eye_scene import VirtualPoseController, make_hand_eye_scene
from core.sim.robot import VirtualRobot, perturb_pose
from core.sim.scenes import make_scene


# ----------------------------------------------------------------------------- robot
def test_path_is_linear_at_speed_with_tool_down():
    rob = VirtualRobot()
    path = rob.path([800, -50, 10], [800, 50, 10], speed_mm_s=5.0, rate_hz=10.0)
    assert len(path) == 201  # 100 mm at 5 mm/s = 20 s, 10 Hz, both ends
    tcp = (path.T_base_flange @ rob.T_flange_tcp)[:, :3, 3]
    np.testing.assert_allclose(tcp, path.tcp_mm, atol=1e-9)
    np.testing.assert_allclose(np.diff(tcp, axis=0), np.tile([0, 0.5, 0], (200, 1)), atol=1e-9)
    R = path.T_base_flange[0, :3, :3] @ rob.T_flange_tcp[:3, :3]
    np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=1e-12)  # torch axis down
    np.testing.assert_allclose(R[:, 0], [0, 1, 0], atol=1e-12)  # tool x along the travel
    with pytest.raises(InputError, match="reach"):
        rob.path([3000, 0, 0], [3100, 0, 0])


def test_reported_pose_noise_has_the_stated_sigma():
    rob = VirtualRobot(pose_noise_mm=0.1, pose_noise_deg=0.02)
    rng = np.random.default_rng(0)
    d_t, d_r = [], []
    for _ in range(4000):
        T = rob.reported_pose(rng)
        d_t.append(T[:3, 3] - rob.T_base_flange[:3, 3])
        dR = rob.T_base_flange[:3, :3].T @ T[:3, :3]
        d_r.append(np.degrees([dR[2, 1], dR[0, 2], dR[1, 0]]))
    assert np.std(d_t) == pytest.approx(0.1, rel=0.05)
    assert np.std(d_r) == pytest.approx(0.02, rel=0.05)


# ----------------------------------------------------------------------------- scene
def test_scene_truth_is_consistent():
    scene = make_scene("hand-eye", seed=2, supersample=1)
    fr = scene.capture(4)
    t = fr.meta["truth"]
    T_f = np.asarray(t["T_base_flange"])
    T_cb = invert_T(T_f @ np.asarray(t["T_flange_cam"])) @ np.asarray(t["T_base_board"])
    np.testing.assert_allclose(T_cb, np.asarray(t["T_cam_board"]), atol=1e-9)
    uv = scene.camera.project((scene.spec.object_points() @ T_cb[:3, :3].T) + T_cb[:3, 3])
    np.testing.assert_allclose(uv, np.asarray(t["corners_px"]), atol=1e-9)
    T_rep = np.asarray(fr.meta["T_base_flange"])
    assert 0 < np.linalg.norm(T_rep[:3, 3] - T_f[:3, 3]) < 1.0  # noisy report, same pose
    assert fr.image.shape == (1024, 1280) and fr.image.dtype == np.uint8
    assert scene.render(4 * scene.hold_frames).meta["pose_index"] == 4


# ----------------------------------------------------------------------------- pose protocol
def test_pose_reply_round_trip_each_format():
    T = perturb_pose(np.eye(4), np.random.default_rng(1), 300.0, 40.0)
    for fmt in rp.POSE_FORMATS:
        line = ps.format_pose_reply(T, fmt)
        assert line.startswith("POSE,") and line.count(",") == rp.n_values(fmt)
        np.testing.assert_allclose(ps.parse_pose_reply(line + "\r\n", fmt), T, atol=1e-4)


def test_pose_reply_errors():
    with pytest.raises(InputError, match="refused the pose request: moving"):
        ps.parse_pose_reply("ERR,moving", "kuka-abc")
    with pytest.raises(InputError, match="7 numbers but the kuka-abc format needs 6.*xyzquat"):
        ps.parse_pose_reply("POSE,1,2,3,1,0,0,0", "kuka-abc")
    with pytest.raises(InputError, match="unexpected answer"):
        ps.parse_pose_reply("HELLO", "kuka-abc")


def test_virtual_controller_over_loopback():
    scene = make_hand_eye_scene(seed=0, controller_format="fanuc-wpr", supersample=1)
    scene.goto(3)
    stream = scene.controller.stream()
    T = ps.query_pose(stream, "fanuc-wpr")
    np.testing.assert_allclose(T, scene.T_reported[3], atol=1e-4)
    assert ps.query_format(stream) == "fanuc-wpr"
    scene.controller.busy = "robot moving"
    with pytest.raises(InputError, match="robot moving"):
        ps.query_pose(stream, "fanuc-wpr")


class _Silent:
    def write(self, data):
        return len(data)

    def readline(self):
        time.sleep(0.01)
        return b""


def test_no_answer_times_out_with_advice():
    with pytest.raises(InputError, match="no answer to POSE\\? within 0.1 s"):
        ps.query_pose(_Silent(), "kuka-abc", where="robot on COM3", timeout_s=0.1)


def test_serial_pose_source_over_a_real_pty(pty_pair):
    import serial

    a, b, _ = pty_pair
    ctrl = VirtualPoseController("abb-quat")
    ctrl.current = perturb_pose(np.eye(4), np.random.default_rng(5), 500.0, 90.0)
    port_b = serial.Serial(b, 115200, timeout=0.05)
    ctrl.serve(port_b)
    try:
        with ps.SerialPoseSource(a, 115200, "abb-quat", timeout_s=2.0) as src:
            T = src.read_pose()
        np.testing.assert_allclose(T, ctrl.current, atol=1e-4)
    finally:
        ctrl.stop()
        port_b.close()


def test_serial_port_that_does_not_exist():
    with pytest.raises(InputError, match="Cannot open the robot port /dev/nonexistent-weldscope"):
        ps.SerialPoseSource("/dev/nonexistent-weldscope").open()


# ----------------------------------------------------------------------------- torch offset
@pytest.mark.parametrize("offset", [0.0, 12.0])
def test_torch_offset_from_the_laser_image(offset):
    from core.laser.stripe import extract_stripe

    scene = make_hand_eye_scene(seed=1, supersample=1)
    rob = scene.robot
    fr = scene.render_torch_offset(plate_offset_mm=offset)
    truth = fr.meta["truth"]["behind_mm"]
    # independent truth: the laser plane (flange frame) on the plate z_tcp = offset at y = 0
    n, d = rob.laser_plane_flange
    tip = rob.T_flange_tcp[:3, 3]
    x = (d - n[2] * (tip[2] + offset)) / n[0]
    assert truth == pytest.approx(-(x - tip[0]), abs=1e-9)
    pts = extract_stripe(fr.image).good()
    res = measure_torch_offset(pts.uv, scene.camera, rob.T_flange_cam, rob.T_flange_tcp, plate_offset_mm=offset, speed_mm_s=5.0)
    assert res.behind_mm == pytest.approx(truth, abs=0.05)
    assert res.lag_s == pytest.approx(truth / 5.0, abs=0.01)
    assert abs(res.angle_deg) < 0.5 and res.span_mm > 40
    assert predict_torch_offset(rob.laser_plane_cam, rob.T_flange_cam, rob.T_flange_tcp, plate_offset_mm=offset) == pytest.approx(truth, abs=1e-9)


def test_torch_offset_line_geometry_and_errors():
    b = np.linspace(-20, 20, 50)
    pts = np.column_stack([-15.0 + 0.1 * b, b, np.zeros_like(b)])  # line 15 mm behind, tilted
    r = summarise_line(pts)
    assert r.behind_mm == pytest.approx(15.0) and r.angle_deg == pytest.approx(math.degrees(math.atan(0.1)))
    r = summarise_line(pts, travel_dir_tcp=(-1, 0, 0))  # travelling the other way: the line is ahead
    assert r.behind_mm == pytest.approx(-15.0)
    with pytest.raises(CalibrationError, match="Only 3 laser-line points"):
        summarise_line(pts[:3])
