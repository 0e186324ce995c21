"""Raven II/IV message classes built at run time from the .msg text shipped in the package.

No catkin build is needed: ``genpy.dynamic.generate_dynamic`` turns the text of
``raven_2/raven_state`` and ``raven_2/raven_automove`` (with the text of the messages they use
appended) into message classes whose md5 sums equal those of the robot's own build. ROS refuses a
connection whose md5 differs, so the state version is selectable.

Only ``genpy`` is imported here (when a class is first built), never ``rospy``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tissuerl.hardware.control.safety import RunLevel  # re-exported: the message field's values

__all__ = [
    "EXPECTED_MD5",
    "STATE_VERSIONS",
    "RavenMessages",
    "RavenState",
    "RunLevel",
    "load_raven_messages",
    "make_automove",
    "state_from_msg",
    "version_for_md5",
]

MSG_DIR = Path(__file__).with_name("msg")

#: md5 sums of the robot's messages (raven-interface.md); a test checks the built classes.
EXPECTED_MD5: dict[str, str] = {
    "raven_state/current": "ce9e7f4969049d8bb365de3c98461a01",
    "raven_state/2016": "173f52385e84b98995f307af4bea25a2",
    "raven_automove": "409f695c901a20d6a1f90a4e55ae6f63",
}

#: Selectable ``raven_2/raven_state`` versions and the .msg file of each.
STATE_VERSIONS: dict[str, str] = {
    "current": "raven_state.msg",  # uw-biorobotics/raven2 master
    "2016": "raven_state_2016.msg",  # before September 2016: no dac_val, jac_vel, jac_f
}

_SEPARATOR = "\n" + "=" * 80 + "\n"
_HEADER = ("std_msgs/Header", "Header.msg")
_TRANSFORM_DEPS = (
    ("geometry_msgs/Transform", "Transform.msg"),
    ("geometry_msgs/Vector3", "Vector3.msg"),
    ("geometry_msgs/Quaternion", "Quaternion.msg"),
)


@dataclass(frozen=True)
class RavenMessages:
    """The message classes for one robot software version.

    Attributes:
        state_version: key of :data:`STATE_VERSIONS`.
        state: the ``raven_2/raven_state`` class.
        automove: the ``raven_2/raven_automove`` class.
    """

    state_version: str
    state: Any
    automove: Any


def _concatenate(core: str, deps: tuple[tuple[str, str], ...]) -> str:
    # The ``gendeps --cat`` layout generate_dynamic expects: core text, then "MSG: type" blocks.
    parts = [(MSG_DIR / core).read_text()]
    parts += [f"MSG: {name}\n" + (MSG_DIR / file).read_text() for name, file in deps]
    return _SEPARATOR.join(parts)


@functools.cache
def load_raven_messages(state_version: str = "current") -> RavenMessages:
    """Build (once per version) the Raven message classes.

    Args:
        state_version: ``"current"`` (md5 ``ce9e7f49...``) or ``"2016"`` (md5 ``173f5238...``).

    Returns:
        The classes, with ``_md5sum`` equal to :data:`EXPECTED_MD5`.

    Raises:
        ValueError: for an unknown version.

    Examples:
        >>> msgs = load_raven_messages("current")
        >>> msgs.state._md5sum
        'ce9e7f4969049d8bb365de3c98461a01'
    """
    if state_version not in STATE_VERSIONS:
        raise ValueError(
            f"unknown raven_state version {state_version!r}: choose one of {sorted(STATE_VERSIONS)}"
        )
    import genpy.dynamic  # ROS 1 Python package; imported only when the hardware layer is used

    state = genpy.dynamic.generate_dynamic(
        "raven_2/raven_state", _concatenate(STATE_VERSIONS[state_version], (_HEADER,))
    )["raven_2/raven_state"]
    automove = genpy.dynamic.generate_dynamic(
        "raven_2/raven_automove", _concatenate("raven_automove.msg", (_HEADER, *_TRANSFORM_DEPS))
    )["raven_2/raven_automove"]
    return RavenMessages(state_version=state_version, state=state, automove=automove)


def version_for_md5(md5: str) -> str | None:
    """The state version whose ``raven_state`` md5 is ``md5``, or None if no shipped one matches."""
    for key, value in EXPECTED_MD5.items():
        if key.startswith("raven_state/") and value == md5:
            return key.split("/", 1)[1]
    return None


@dataclass(frozen=True)
class RavenState:
    """One ``/ravenstate`` sample in the units tissuerl uses.

    Attributes:
        pos_um: current wrist positions, microns, float64 ``[A, 3]`` (each arm in its base frame).
        pos_d_um: desired positions, microns, ``[A, 3]``.
        runlevel: the robot's run level.
        sublevel: the robot's sublevel.
        stamp_s: header stamp, seconds (robot clock).
        received_s: ``time.monotonic()`` when it arrived here, seconds.
        seq: header sequence number.
    """

    pos_um: np.ndarray
    pos_d_um: np.ndarray
    runlevel: RunLevel | int
    sublevel: int
    stamp_s: float
    received_s: float
    seq: int


def state_from_msg(msg: Any, received_s: float) -> RavenState:
    """Convert a ``raven_state`` message (positions in integer microns) to a :class:`RavenState`."""
    pos = np.asarray(msg.pos, dtype=np.float64).reshape(-1, 3)
    pos_d = np.asarray(msg.pos_d, dtype=np.float64).reshape(-1, 3)
    try:
        runlevel: RunLevel | int = RunLevel(msg.runlevel)
    except ValueError:  # a robot build with extra levels: keep the number, it is never PEDAL_DN
        runlevel = int(msg.runlevel)
    return RavenState(
        pos_um=pos,
        pos_d_um=pos_d,
        runlevel=runlevel,
        sublevel=int(msg.sublevel),
        stamp_s=msg.hdr.stamp.to_sec(),
        received_s=received_s,
        seq=int(msg.hdr.seq),
    )


def make_automove(messages: RavenMessages, increment_um: np.ndarray, seq: int, stamp: Any) -> Any:
    """Build a ``raven_automove`` carrying integer-micron translations and identity rotations.

    Args:
        messages: the classes from :func:`load_raven_messages`.
        increment_um: per-arm increments, microns, ``[A, 3]`` with ``A`` <= 2 (an arm without
            a row, as for a one-arm link, is sent no motion); must already be whole numbers
            (the robot truncates with ``int()``; the caller carries the remainder).
        seq: header sequence number.
        stamp: a ``genpy.Time`` for the header.

    Returns:
        The message. The rotation is always the unit quaternion ``w = 1``: the robot applies a
        rotation only when it is not the identity, and an all-zero quaternion corrupts it.
    """
    msg = messages.automove()
    msg.hdr.seq = seq
    msg.hdr.stamp = stamp
    msg.del_pos = [0] * 6  # ignored by r2_control; the grasper cannot be commanded this way
    increment_um = np.asarray(increment_um, dtype=np.float64).reshape(-1, 3)
    if len(increment_um) > len(msg.tf_incr):
        raise ValueError(f"{len(increment_um)} arms' increments for {len(msg.tf_incr)} arms")
    for arm, transform in enumerate(msg.tf_incr):
        x, y, z = increment_um[arm] if arm < len(increment_um) else (0.0, 0.0, 0.0)
        transform.translation.x, transform.translation.y = float(x), float(y)
        transform.translation.z = float(z)
        transform.rotation.x = transform.rotation.y = transform.rotation.z = 0.0
        transform.rotation.w = 1.0
    return msg
