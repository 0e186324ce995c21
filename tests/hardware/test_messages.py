"""The shipped .msg texts build classes with the robot's md5 sums (raven-interface.md)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("genpy", reason="needs Debian's python3-genpy")

from tissuerl.hardware.ros.messages import (  # noqa: E402
    EXPECTED_MD5,
    RunLevel,
    load_raven_messages,
    make_automove,
    state_from_msg,
    version_for_md5,
)

# Copied by hand from raven-interface.md, so that a typo in EXPECTED_MD5 fails too.
INTERFACE_MD5 = {
    "current": "ce9e7f4969049d8bb365de3c98461a01",
    "2016": "173f52385e84b98995f307af4bea25a2",
    "automove": "409f695c901a20d6a1f90a4e55ae6f63",
}


@pytest.mark.parametrize("version", ["current", "2016"])
def test_md5_sums_equal_the_robots(version: str) -> None:
    msgs = load_raven_messages(version)
    assert msgs.state._md5sum == INTERFACE_MD5[version] == EXPECTED_MD5[f"raven_state/{version}"]
    assert msgs.state._type == "raven_2/raven_state"
    assert msgs.automove._md5sum == INTERFACE_MD5["automove"] == EXPECTED_MD5["raven_automove"]
    assert msgs.automove._type == "raven_2/raven_automove"


def test_versions_differ_by_the_three_fields() -> None:
    new = set(load_raven_messages("current").state.__slots__)
    old = set(load_raven_messages("2016").state.__slots__)
    assert new - old == {"dac_val", "jac_vel", "jac_f"}
    assert version_for_md5(INTERFACE_MD5["2016"]) == "2016"
    assert version_for_md5("0" * 32) is None


def test_unknown_version_is_refused_with_the_choices() -> None:
    with pytest.raises(ValueError, match="current"):
        load_raven_messages("2014")


def test_automove_round_trip_carries_identity_rotation() -> None:
    from io import BytesIO

    import genpy

    msgs = load_raven_messages()
    msg = make_automove(msgs, np.array([[3.0, -2, 1], [0, 0, -7]]), seq=5, stamp=genpy.Time(2, 0))
    buf = BytesIO()
    msg.serialize(buf)
    back = msgs.automove().deserialize(buf.getvalue())
    assert back.hdr.seq == 5
    assert [t.translation.x for t in back.tf_incr] == [3.0, 0.0]
    assert back.tf_incr[1].translation.z == -7.0
    assert all(t.rotation.w == 1.0 and t.rotation.x == 0.0 for t in back.tf_incr)


def test_a_one_arm_increment_leaves_the_other_arm_still() -> None:
    """``RavenLink(num_arms=1)`` sends ``[1, 3]`` increments: the second arm gets no motion
    and an identity rotation (it raised IndexError on every tick, and nothing was sent)."""
    import genpy

    msgs = load_raven_messages()
    msg = make_automove(msgs, np.array([[3.0, -2, 1]]), seq=1, stamp=genpy.Time(2, 0))
    assert [t.translation.x for t in msg.tf_incr] == [3.0, 0.0]
    assert (msg.tf_incr[1].translation.y, msg.tf_incr[1].translation.z) == (0.0, 0.0)
    assert msg.tf_incr[1].rotation.w == 1.0
    with pytest.raises(ValueError, match="3 arms"):
        make_automove(msgs, np.zeros((3, 3)), seq=1, stamp=genpy.Time(2, 0))


def test_state_conversion_keeps_microns_and_run_level() -> None:
    import genpy

    msgs = load_raven_messages("2016")
    msg = msgs.state()
    msg.pos = [1, 2, 3, -4, -5, -6]
    msg.runlevel = 3
    msg.hdr.stamp = genpy.Time(1, 500_000_000)
    state = state_from_msg(msg, received_s=7.0)
    assert state.pos_um.tolist() == [[1, 2, 3], [-4, -5, -6]]
    assert state.runlevel is RunLevel.PEDAL_DN
    assert state.stamp_s == pytest.approx(1.5)


def test_importing_tissuerl_hardware_does_not_import_rospy() -> None:
    code = (
        "import sys, tissuerl, tissuerl.hardware as h; h.SafetyLimits; h.RavenLink; h.VisualServo;"
        "h.RosImageSource; h.FakeWorld; assert 'rospy' not in sys.modules, 'rospy imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
