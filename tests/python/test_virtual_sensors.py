"""Virtual accelerometers against motions whose accelerations are known."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_sites import asf_skeleton

from sparsemocap.errors import SensorError
from sparsemocap.forward_kinematics import motion_positions
from sparsemocap.sites import SensorSite, default_sites
from sparsemocap.skeleton import Motion, Skeleton, identity_rotations
from sparsemocap.virtual_sensors import (
    GRAVITY,
    SensorSignals,
    body_heading,
    default_step,
    free_acceleration,
    second_derivative,
    simulate,
    site_kinematics,
    specific_force,
)

G = 9.81


def still(skeleton: Skeleton, n: int = 12, fps: float = 120.0, root_rot: Rotation | None = None) -> Motion:
    rot = identity_rotations(n, skeleton.n_nodes)
    if root_rot is not None:
        rot[:, 0] = root_rot.as_quat()
    return Motion(skeleton, fps, np.tile([0.3, 1.0, -0.2], (n, 1)), rot)


def sinc2(theta: np.ndarray | float) -> np.ndarray | float:
    """Gain of the central second difference at phase step ``theta = ω h dt``."""
    return (np.sin(theta / 2) / (theta / 2)) ** 2


def arm(radius: float) -> Skeleton:
    """Root plus one child at ``radius`` along X (a rigid arm)."""
    return Skeleton(
        ("root", "tip"),
        np.array([-1, 0]),
        np.array([[0, 0, 0], [radius, 0, 0]]),
        ("XYZ", ""),
        np.array([False, True]),
        name="arm",
    )


def test_motionless_reads_gravity_along_local_up() -> None:
    sk = asf_skeleton()
    sig = simulate(still(sk), default_sites(sk))
    np.testing.assert_allclose(sig.values, np.broadcast_to([0, G, 0], sig.values.shape), atol=1e-12)


def test_motionless_with_mount_rotation() -> None:
    sk = asf_skeleton()
    # sensor x axis along the joint's y axis: the sensor's +x points up
    mount = Rotation.from_euler("z", 90, degrees=True).as_quat()
    site = SensorSite("lwrist", "lradius", [0.1, 0, 0], mount)
    sig = simulate(still(sk), [site])
    np.testing.assert_allclose(sig.values[:, 0], np.tile([G, 0, 0], (sig.n_frames, 1)), atol=1e-12)


def test_motionless_lying_body() -> None:
    sk = asf_skeleton()
    lying = Rotation.from_euler("x", -90, degrees=True)  # face up: body +Z now points up
    sig = simulate(still(sk, root_rot=lying), default_sites(sk))
    np.testing.assert_allclose(sig.values, np.broadcast_to([0, 0, G], sig.values.shape), atol=1e-12)


@pytest.mark.parametrize("step", [1, 3])
def test_circle_reads_centripetal_plus_gravity(step: int) -> None:
    radius, omega, fps, n = 0.4, 2 * np.pi * 1.5, 120.0, 240
    t = np.arange(n) / fps
    rot = identity_rotations(n, 2)
    rot[:, 0] = Rotation.from_rotvec(np.outer(omega * t, [0, 1, 0])).as_quat()
    motion = Motion(arm(radius), fps, np.zeros((n, 3)), rot)
    sig = simulate(motion, [SensorSite("tip", "tip")], step=step)
    gain = sinc2(omega * step / fps)
    expected = np.array([-(omega**2) * radius * gain, G, 0.0])  # centre along -x of the sensor
    inner = sig.values[step : n - step, 0]
    np.testing.assert_allclose(inner, np.tile(expected, (n - 2 * step, 1)), atol=1e-9)
    # edge frames hold the nearest world acceleration, which has turned a little
    np.testing.assert_allclose(
        sig.values[:, 0], np.tile(expected, (n, 1)), atol=omega**2 * radius * omega * step / fps
    )
    assert abs(gain - 1) < 0.02  # and close to the ideal ω²r for these steps
    assert -sig.values[:, 0, 0].mean() == pytest.approx(omega**2 * radius, rel=0.02)


def test_linear_acceleration_of_the_root_is_exact() -> None:
    sk = asf_skeleton()
    n, fps, a = 50, 100.0, np.array([2.0, -1.0, 0.5])
    t = np.arange(n) / fps
    motion = Motion(sk, fps, 0.5 * np.outer(t**2, a) + [0, 1, 0], identity_rotations(n, sk.n_nodes))
    for step in (1, 2, 5):
        sig = simulate(motion, default_sites(sk), step=step)
        np.testing.assert_allclose(sig.values, np.broadcast_to(a - GRAVITY, sig.values.shape), atol=1e-8)


def test_second_derivative_stencil_and_edges() -> None:
    fps, n, omega = 120.0, 200, 2 * np.pi * 3
    x = np.sin(omega * np.arange(n) / fps)[:, None]
    for h in (1, 2, 4, 8):
        acc = second_derivative(x, fps, step=h)
        assert acc.shape == x.shape
        np.testing.assert_allclose(
            acc[h : n - h], -(omega**2) * sinc2(omega * h / fps) * x[h : n - h], atol=1e-8
        )
        np.testing.assert_array_equal(acc[:h], np.repeat(acc[h : h + 1], h, axis=0))
        np.testing.assert_array_equal(acc[n - h :], np.repeat(acc[n - h - 1 : n - h], h, axis=0))


def test_wider_step_attenuates_noise() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(scale=1e-3, size=(20000, 3))
    fps = 120.0
    std1 = second_derivative(x, fps, 1).std()
    std4 = second_derivative(x, fps, 4).std()
    # white noise: std = σ·√6·(fps/h)², so a 4× wider step is 16× quieter
    assert std1 == pytest.approx(1e-3 * np.sqrt(6) * fps**2, rel=0.03)
    assert std1 / std4 == pytest.approx(16, rel=0.05)


def test_second_derivative_short_and_invalid() -> None:
    assert not second_derivative(np.ones((2, 3)), 30).any()
    assert second_derivative(np.zeros((0, 3)), 30).shape == (0, 3)
    x = (np.arange(5.0) ** 2)[:, None]  # ẍ = 2 per frame², step 4 shrinks to 2
    np.testing.assert_allclose(second_derivative(x, 1.0, step=4), 2.0)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(SensorError, match="step"):
            second_derivative(x, 30, step=bad)  # type: ignore[arg-type]
    with pytest.raises(SensorError, match="frame rate"):
        second_derivative(x, 0.0)


def test_default_step() -> None:
    assert [default_step(f) for f in (10, 24, 30, 50, 60, 100, 120, 240)] == [1, 1, 1, 2, 2, 3, 4, 8]
    with pytest.raises(SensorError):
        default_step(0)


def test_step_defaults_to_about_a_thirtieth_of_a_second() -> None:
    sk = asf_skeleton()
    sig = simulate(still(sk, fps=120), default_sites(sk))
    assert sig.metadata["step"] == "4"


def test_site_kinematics_offsets_and_orientations() -> None:
    sk = asf_skeleton()
    yaw = Rotation.from_euler("y", 30, degrees=True)
    motion = still(sk, n=3, root_rot=yaw)
    sites = default_sites(sk, ["lwrist", "pelvis"])
    pos, ori = site_kinematics(motion, sites)
    pose = motion_positions(motion)
    j = sk.index("lradius")
    np.testing.assert_allclose(pos[:, 0], pose.positions[:, j] + yaw.apply(np.array(sites[0].offset)))
    np.testing.assert_allclose(pos[:, 1], motion.root_translation)
    np.testing.assert_allclose(Rotation.from_quat(ori[:, 1]).as_quat(), np.tile(yaw.as_quat(), (3, 1)))
    with pytest.raises(SensorError, match="no node"):
        site_kinematics(motion, [SensorSite("x", "nowhere")])


def test_free_acceleration_in_the_heading_frame() -> None:
    sk = asf_skeleton()
    n, fps = 40, 60.0
    t = np.arange(n) / fps
    a = 3.0
    rot = identity_rotations(n, sk.n_nodes)
    rot[:, 0] = Rotation.from_euler("y", 90, degrees=True).as_quat()  # body faces world +X
    motion = Motion(sk, fps, np.outer(0.5 * a * t**2, [1, 0, 0]), rot)
    sig = simulate(motion, default_sites(sk), kind="free")
    assert sig.kind == "free"
    np.testing.assert_allclose(sig.values, np.broadcast_to([0, 0, a], sig.values.shape), atol=1e-8)
    rest = simulate(still(sk), default_sites(sk), kind="free")
    np.testing.assert_allclose(rest.values, 0.0, atol=1e-12)
    pose = motion_positions(motion)
    pos, _ = site_kinematics(motion, default_sites(sk))
    direct = free_acceleration(pos, body_heading(sk, pose), fps, 2)
    np.testing.assert_allclose(direct, sig.values, atol=1e-8)
    with pytest.raises(SensorError, match="frames"):
        free_acceleration(pos[:-1], body_heading(sk, pose), fps)


def test_specific_force_shape_checks() -> None:
    with pytest.raises(SensorError, match="do not match"):
        specific_force(np.zeros((4, 2, 3)), np.zeros((4, 1, 4)), 30)


def test_simulate_resamples_to_the_output_rate() -> None:
    radius, omega, fps, n = 0.3, 2 * np.pi * 0.5, 120.0, 241  # 2 s
    t = np.arange(n) / fps
    rot = identity_rotations(n, 2)
    rot[:, 0] = Rotation.from_rotvec(np.outer(omega * t, [0, 0, 1])).as_quat()  # turns about z
    motion = Motion(arm(radius), fps, np.zeros((n, 3)), rot, source="arm.amc")
    src = simulate(motion, [SensorSite("tip", "tip")], step=4)
    out = simulate(motion, [SensorSite("tip", "tip")], fps_out=30.0, step=4)
    assert out.fps == 30.0 and out.n_frames == 61
    np.testing.assert_allclose(out.times, np.arange(61) / 30.0)
    np.testing.assert_allclose(out.values, src.values[::4], atol=1e-9)  # the grids coincide
    assert out.source == "arm.amc" and out.sites == ("tip",)
    # gravity rotates in the sensor frame as the arm turns about z
    ang = omega * out.times
    np.testing.assert_allclose(out.values[1:-1, 0, 1], G * np.cos(ang[1:-1]), atol=1e-6)
    np.testing.assert_allclose(
        out.values[1:-1, 0, 0], G * np.sin(ang[1:-1]) - omega**2 * radius * sinc2(omega * 4 / fps), atol=1e-6
    )


def test_simulate_rejects_bad_arguments() -> None:
    sk = asf_skeleton()
    motion = still(sk)
    with pytest.raises(SensorError, match="kind"):
        simulate(motion, default_sites(sk), kind="gyro")
    with pytest.raises(SensorError, match="output rate"):
        simulate(motion, default_sites(sk), fps_out=-1)
    with pytest.raises(SensorError, match="step"):
        simulate(motion, default_sites(sk), step=0)


def test_sensor_signals_container() -> None:
    values = np.arange(2 * 3 * 3, dtype=float).reshape(2, 3, 3)
    sig = SensorSignals([0.0, 0.1], values, ("a", "b", "c"), 10.0)
    sub = sig.select(["c", "a"])
    np.testing.assert_array_equal(sub.values, values[:, [2, 0]])
    assert sub.sites == ("c", "a")
    np.testing.assert_array_equal(sig.features()[1], values[1].ravel())
    with pytest.raises(SensorError, match="no sensor site"):
        sig.select(["d"])
    with pytest.raises(SensorError, match="shape"):
        SensorSignals([0.0], values, ("a", "b", "c"), 10.0)
    with pytest.raises(SensorError, match="repeat"):
        SensorSignals([0.0, 1.0], values, ("a", "a", "c"), 10.0)
    with pytest.raises(SensorError, match="kind"):
        SensorSignals([0.0, 1.0], values, ("a", "b", "c"), 10.0, kind="x")
    with pytest.raises(SensorError, match="rate"):
        SensorSignals([0.0, 1.0], values, ("a", "b", "c"), 0.0)


@pytest.mark.slow
@pytest.mark.parametrize(
    "take, lo, hi",
    [
        ("sneak2StepsLStart", 9.0, 11.0),
        ("grabHighR", 9.0, 11.0),
        ("depositFloorR", 9.0, 11.0),
        # arm swings of jogging and throwing add centripetal acceleration
        ("jogLeftCircle4StepsRstart", 9.5, 14.0),
        ("throwBasketball", 9.5, 14.0),
    ],
)
def test_real_hdm05_magnitudes(hdm05_dir: Path, take: str, lo: float, hi: float) -> None:
    asf_amc = pytest.importorskip("sparsemocap.asf_amc", reason="ASF/AMC reader not available")
    amc = sorted((hdm05_dir / "amc" / take).glob("HDM_bd_*.amc"))[0]
    asf = asf_amc.read_asf(hdm05_dir / "asf" / "HDM_bd.asf")
    motion = asf_amc.read_amc(amc, asf)
    sig = simulate(motion, default_sites(asf.skeleton), fps_out=30.0)
    mag = np.linalg.norm(sig.values, axis=2)
    assert np.all(np.isfinite(sig.values))
    assert sig.n_frames == int(np.floor(motion.duration * 30 + 1e-9)) + 1
    for s in (0, 1):  # wrists
        assert lo < np.median(mag[:, s]) < hi, (take, sig.sites[s], np.median(mag[:, s]))
    assert mag.max() < 100.0
    assert 9.0 < np.median(mag[:, sig.sites.index("pelvis")]) < 11.0
