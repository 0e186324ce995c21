"""The Raven's ROS 1 interface: messages, the robot link, camera topics, graph checks, dry run.

- :mod:`~tissuerl.hardware.ros.messages`: ``raven_2`` message classes built from the shipped
  ``.msg`` text (``msg/``), selectable by robot software version.
- :mod:`~tissuerl.hardware.ros.link`: :class:`RavenLink`, the client of ``r2_control``.
- :mod:`~tissuerl.hardware.ros.camera`: image and ground-truth marker topics as frame sources,
  and stereo pairs from two image topics.
- :mod:`~tissuerl.hardware.ros.graph`: bounded look-ups of publishers and their md5 sums.
- :mod:`~tissuerl.hardware.ros.dry_run`: check that a run could start, moving nothing.

Names load on first use: ``rospy`` is imported only when a node, topic or link is made.
"""

from __future__ import annotations

from tissuerl._lazy import lazy_exports

__all__ = [
    "EXPECTED_MD5",
    "STATE_VERSIONS",
    "DryRunReport",
    "Frame",
    "ImageEncodingError",
    "MarkerTopicSource",
    "PublisherInfo",
    "RavenConnectionError",
    "RavenLink",
    "RavenMessages",
    "RavenState",
    "RavenTopics",
    "RavenVersionError",
    "RosFrameStream",
    "RosImageSource",
    "RosStereoSource",
    "RunLevel",
    "SafetyEvent",
    "StereoFrame",
    "decode_image",
    "dry_run",
    "ensure_node",
    "load_raven_messages",
    "probe_publishers",
]

_WHERE = {
    "EXPECTED_MD5": "messages",
    "STATE_VERSIONS": "messages",
    "RavenMessages": "messages",
    "RavenState": "messages",
    "RunLevel": "messages",
    "load_raven_messages": "messages",
    "PublisherInfo": "graph",
    "probe_publishers": "graph",
    "RavenConnectionError": "link",
    "RavenLink": "link",
    "RavenTopics": "link",
    "RavenVersionError": "link",
    "SafetyEvent": "link",
    "ensure_node": "link",
    "Frame": "camera",
    "ImageEncodingError": "camera",
    "MarkerTopicSource": "camera",
    "RosFrameStream": "camera",
    "RosImageSource": "camera",
    "RosStereoSource": "camera",
    "StereoFrame": "camera",
    "decode_image": "camera",
    "DryRunReport": "dry_run",
    "dry_run": "dry_run",
}

__getattr__, __dir__ = lazy_exports(__name__, _WHERE, __all__)
