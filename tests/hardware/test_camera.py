"""Image decoding (pure) and the ROS image topic source against the fake Raven's camera."""

from __future__ import annotations

import time

import numpy as np
import pytest

from tissuerl.hardware.fake.kinematic_world import FakeWorld

sensor_msgs = pytest.importorskip("sensor_msgs.msg", reason="needs Debian's python3-sensor-msgs")

from tissuerl.hardware.ros.camera import (  # noqa: E402
    ImageEncodingError,
    clock_pair,
    decode_image,
    taken_s,
)


def image_msg(rgb: np.ndarray, encoding: str, pad: int = 0):
    img = {"rgb8": rgb, "bgr8": rgb[..., ::-1], "mono8": rgb[..., 0], "rgba8": None}[encoding]
    if encoding == "rgba8":
        img = np.concatenate([rgb, np.full(rgb.shape[:2] + (1,), 255, np.uint8)], axis=2)
    rows = img.reshape(img.shape[0], -1)
    rows = np.concatenate([rows, np.zeros((rows.shape[0], pad), np.uint8)], axis=1)
    return sensor_msgs.Image(
        height=img.shape[0],
        width=img.shape[1],
        encoding=encoding,
        step=rows.shape[1],
        data=rows.tobytes(),
    )


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "rgba8"])
@pytest.mark.parametrize("pad", [0, 4])
def test_colour_encodings_decode_to_rgb(encoding: str, pad: int) -> None:
    rgb = np.random.default_rng(0).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    np.testing.assert_array_equal(decode_image(image_msg(rgb, encoding, pad)), rgb)


def test_mono8_becomes_grey_rgb() -> None:
    rgb = np.random.default_rng(0).integers(0, 256, (4, 6, 3), dtype=np.uint8)
    out = decode_image(image_msg(rgb, "mono8"))
    assert out.shape == (4, 6, 3)
    for c in range(3):
        np.testing.assert_array_equal(out[..., c], rgb[..., 0])


def test_unsupported_or_short_images_raise_clearly() -> None:
    rgb = np.zeros((2, 2, 3), np.uint8)
    msg = image_msg(rgb, "rgb8")
    msg.encoding = "bayer_rggb8"
    with pytest.raises(ImageEncodingError, match="bayer_rggb8.*rgb8"):
        decode_image(msg)
    msg = image_msg(rgb, "rgb8")
    msg.data = msg.data[:-1]
    with pytest.raises(ImageEncodingError, match="bytes"):
        decode_image(msg)


def test_fake_world_draws_markers_where_it_reports_them() -> None:
    world = FakeWorld()
    pos = world.home_um + np.array([[1000.0, -500, 0], [-800, 300, 0]])
    img = world.render(pos)
    markers = world.markers(pos)
    for (u, v), colour in zip(markers, [(0, 0, 255)] * 2 + [(0, 255, 0)] * 4, strict=True):
        np.testing.assert_array_equal(img[round(v), round(u)], colour)
    # drawn at sub-pixel positions: the tracker's centroids are the reported pixels (0.53 px
    # off when the discs were drawn at whole pixels; 0.06 px at most over 40 random poses)
    from tissuerl.vision import MarkerTracker

    tracker = MarkerTracker()
    tracker.reset(expected={"robot": markers[:2], "tissue": markers[2:]})
    found = tracker.track(img).measured
    np.testing.assert_allclose(found["robot"], markers[:2], atol=0.15)
    np.testing.assert_allclose(found["tissue"], markers[2:], atol=0.15)
    hidden = world.render(pos, occluded={"wrist0"})
    u, v = np.round(markers[0]).astype(int)
    assert not np.array_equal(hidden[v, u], [0, 0, 255])
    assert np.isnan(world.markers(pos, {"wrist0"})[0]).all()


def test_taken_s_moves_a_stamp_onto_the_monotonic_clock() -> None:
    assert taken_s(100.0, 5.0, 100.02) == pytest.approx(4.98)  # 20 ms old on arrival
    assert taken_s(0.0, 5.0, 100.02) == 5.0  # unstamped: taken on arrival
    assert taken_s(100.05, 5.0, 100.02) == 5.0  # a sender clock ahead never dates it later


def test_clock_pair_skips_a_read_preempted_between_the_clocks() -> None:
    """A thread preempted between reading ROS time and the monotonic clock (here: 30 ms)
    would shift that message's stamp on the monotonic clock by half the stall; the pair of the
    tightest read is kept. (Two messages of one exposure came out 2.5 ms apart at load 7.)"""
    stalls = iter([0.03, 0.0, 0.0])

    def ros_now_s() -> float:
        now = time.monotonic() + 100.0
        time.sleep(next(stalls))
        return now

    mono, ros = clock_pair(ros_now_s)
    assert abs(ros - 100.0 - mono) < 2e-3
    stalls = iter([0.03])
    mono, ros = clock_pair(ros_now_s, reads=1)
    assert abs(ros - 100.0 - mono) > 1e-2  # one read keeps the stall


@pytest.mark.ros
def test_ground_truth_markers_carry_the_time_of_their_image(start_fake_raven) -> None:
    """The marker topic is stamped like the image it belongs to; both come out on one clock."""
    from tissuerl.hardware.ros.camera import MarkerTopicSource, RosImageSource

    start_fake_raven("--camera-rate", "2")  # exposures 0.5 s apart: the pairs below are one each
    with RosImageSource() as camera, MarkerTopicSource() as markers:
        for _ in range(3):
            frame = camera.read(time.monotonic(), timeout_s=3.0)
            assert frame is not None
            time.sleep(0.05)  # its markers are published with it
            wrists, taken = markers(-np.inf, 1.0)
            assert wrists is not None
            # the same exposure: arrival times would differ by the image's publishing time
            assert abs(taken - frame.captured_s) < 2e-3, (taken, frame.captured_s)
            assert frame.captured_s < frame.received_s


@pytest.mark.ros
@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "mono8"])
def test_ros_image_source_reads_the_fake_camera(start_fake_raven, encoding: str) -> None:
    from tissuerl.hardware.ros.camera import MarkerTopicSource, RosImageSource

    start_fake_raven("--image-encoding", encoding, "--rate", "200")
    world = FakeWorld()
    expected = world.render(world.home_um)
    if encoding == "mono8":
        expected = np.repeat(expected.mean(axis=2).astype(np.uint8)[..., None], 3, axis=2)
    with RosImageSource("/camera/image_raw") as camera, MarkerTopicSource() as markers:
        frame = camera.read(timeout_s=5.0)
        assert frame is not None and frame.image.dtype == np.uint8
        assert 0.0 <= frame.received_s - frame.captured_s < 0.5  # stamped when it was taken
        np.testing.assert_array_equal(frame.image, expected)
        t0, timeout_s = time.monotonic(), 5.0
        later = camera.read(after_s=t0, timeout_s=timeout_s)  # a frame taken from now on
        assert later is not None and later.seq > frame.seq and later.captured_s > t0
        # it had to wait for that frame, and returned on its arrival, not at the timeout (a
        # 30 Hz camera sends one within 33 ms on an idle machine; the timeout is the read's own
        # clock, not a guess about the machine's load)
        assert time.monotonic() - t0 < timeout_s
        wrists, _ = markers(time.monotonic(), 2.0)
        np.testing.assert_allclose(wrists, world.home_px)


@pytest.mark.ros
def test_the_camera_topic_records_as_a_demonstration(start_fake_raven, tmp_path) -> None:
    from tissuerl.demos import Demonstration, record_source
    from tissuerl.hardware.ros.camera import RosImageSource
    from tissuerl.vision import FrameSource, default_color_classes

    start_fake_raven()
    world = FakeWorld()
    with RosImageSource() as camera:
        stream = camera.stream(fps=30.0, timeout_s=5.0)
        assert isinstance(stream, FrameSource) and stream.size == (644, 482)
        demo = record_source(
            stream,
            tmp_path / "cam.mkv",
            control_period=0.5,
            classes=default_color_classes(4, 2),
            max_frames=4,
        )
    assert isinstance(demo, Demonstration) and demo.metadata.num_frames == 4
    assert demo.metadata.source == "RosFrameStream"
    frames = list(demo.frames())
    assert len(frames) == 4
    np.testing.assert_array_equal(frames[0], world.render(world.home_um))  # lossless


def test_docs_examples_run() -> None:
    import doctest

    import tissuerl.hardware.ros.camera

    assert doctest.testmod(tissuerl.hardware.ros.camera).failed == 0
