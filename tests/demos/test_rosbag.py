"""ROS 1 bags written with rosbags load into the same transitions as the video."""

from __future__ import annotations

import json

import pytest

from tissuerl.demos import (
    BagDemonstration,
    DemoError,
    demo_to_bag,
    load_demonstrations,
    sidecar_path,
    write_bag,
)


def test_bag_gives_the_same_transitions_as_the_video(scripted, tmp_path):
    video = scripted.demonstration.path
    bag = demo_to_bag(video, tmp_path / "demo.bag", topic="/raven/camera/image_raw")
    from rosbags.rosbag1 import Reader

    with Reader(bag) as reader:  # a real bag, as a ROS tool would see it
        assert [c.topic for c in reader.connections] == ["/raven/camera/image_raw"]
        assert reader.connections[0].msgtype == "sensor_msgs/msg/Image"
        assert reader.message_count == scripted.demonstration.metadata.num_frames
    from_video = load_demonstrations(video, progress=False, verbose=False)
    from_bag = load_demonstrations(bag, progress=False, verbose=False)
    assert from_bag.kept == from_video.kept == scripted.truth.shape[0]
    assert (from_bag.transitions == from_video.transitions).all()


def test_bag_errors_name_the_file(scripted, tmp_path):
    demo = scripted.demonstration
    bag = tmp_path / "run.bag"
    write_bag(bag, demo.frames(), demo.metadata.fps, topic="/cam")
    with pytest.raises(DemoError, match="no sidecar") as err:
        BagDemonstration(bag)
    assert "run.bag" in str(err.value)
    demo.metadata.with_(extra={"topic": "/other"}).write(sidecar_path(bag))
    with pytest.raises(DemoError, match="no sensor_msgs/Image topic '/other'"):
        BagDemonstration(bag)
    d = json.loads(sidecar_path(bag).read_text())
    d["extra"]["topic"] = "/cam"
    d["fps"] = 2 * d["fps"]
    sidecar_path(bag).write_text(json.dumps(d))
    with pytest.raises(DemoError, match="images come at 4 fps but the sidecar says 8 fps"):
        load_demonstrations(bag, progress=False)
    (tmp_path / "junk.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 64)
    demo.metadata.write(sidecar_path(tmp_path / "junk.bag"))
    with pytest.raises(DemoError, match="unreadable bag") as err:
        load_demonstrations(tmp_path / "junk.bag", progress=False)
    assert "junk.bag" in str(err.value)
