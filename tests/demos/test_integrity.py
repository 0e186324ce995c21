"""Damaged demonstrations are never accepted: per-frame checksums, file size, frame count.

The property tests damage copies of one small recording (a synthetic scene, 9 frames at
320x240, recorded once per module) in the ways a disk, a transfer or a careless tool does:
bit flips, truncation, zeroed ranges, appended garbage. Each case must raise
:class:`DemoError` naming the damaged file and leave a replay buffer as it was. A case that
the loader accepts is allowed only if the damaged file decodes to exactly the recorded
pixels (the damage hit bytes that do not change what decodes, e.g. Matroska's cue index):
those are counted as equivalent and reported, and at least 200 cases per property must be
real damage. Each case runs under a watchdog (``faulthandler``: a hang dumps the stacks and
ends the run) and a hypothesis deadline, so nothing can hang the suite.
"""

from __future__ import annotations

import contextlib
import faulthandler
import json
import shutil
import warnings
from collections import Counter
from datetime import timedelta
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from tissuerl.demos import DemoError, DemoRecorder, load_demonstrations, sidecar_path
from tissuerl.demos.metadata import UnverifiedDemoWarning
from tissuerl.vision import TrackerConfig
from tissuerl.vision.synthetic import render_scene

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

SIZE = (320, 240)
NUM_FRAMES = 9
MIN_REAL_DAMAGE = 200
EXAMPLES = 300  # per property; a few damaged copies may be equivalent (counted, not passed)
CASE_WATCHDOG_S = 60.0  # a case normally takes a fraction of a second


def _settings(max_examples: int) -> settings:
    return settings(
        max_examples=max_examples,
        deadline=timedelta(seconds=20),
        database=None,  # no .hypothesis folder in the tree
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    )


@contextlib.contextmanager
def _watchdog():
    """Ends the test run with every thread's stack if a case hangs (a C-level hang included)."""
    faulthandler.dump_traceback_later(CASE_WATCHDOG_S, exit=True)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()


# -- the recording ----------------------------------------------------------------------------
def _scene(i: int) -> tuple[np.ndarray, np.ndarray]:
    tissue = np.array([[100.0, 70.0], [220.0, 70.0], [160.0, 110.0], [160.0, 170.0]])
    robot = np.array([[120.0, 140.0], [200.0, 140.0]])
    return tissue + [1.5 * i, 0.5 * i], robot + [1.0 * i, -0.5 * i]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A 9-frame synthetic demonstration (4 fps, 2 frames per period), its frames and layout."""
    out = tmp_path_factory.mktemp("integrity")
    frames = [render_scene(*_scene(i), size=SIZE) for i in range(NUM_FRAMES)]
    tissue, robot = _scene(0)
    with DemoRecorder(
        out / "demo.mkv",
        fps=4.0,
        control_period=0.5,
        classes=TrackerConfig().classes,
        layout={"tissue": tissue, "robot": robot},
        targets=tissue + 5.0,
        source="test",
    ) as rec:
        for frame in frames:
            rec.write(frame)
    return rec.demonstration.path, frames


def _load(path, buffer=None):
    return load_demonstrations(path, buffer, progress=False, verbose=False)


def _copy(src: Path, dst_dir: Path, name: str = "demo.mkv") -> Path:
    dst = dst_dir / name
    shutil.copy(src, dst)
    shutil.copy(sidecar_path(src), sidecar_path(dst))
    return dst


def _undamaged_twin(path: Path) -> Path:
    """An intact copy loaded before the damaged one: its transitions must not get through."""
    twin = path.with_name("good" + path.suffix)
    shutil.copy(path, twin)
    shutil.copy(sidecar_path(path), sidecar_path(twin))
    return twin


def _buffer(seed_td) -> TensorDictReplayBuffer:
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
    buffer.extend(seed_td.clone())
    return buffer


def _assert_unchanged(buffer, seed_td) -> None:
    assert len(buffer) == len(seed_td)
    stored = buffer.storage[: len(seed_td)]
    for key in ("tissue_px", "robot_px", "action"):
        assert torch.equal(stored[key], seed_td[key])


def _decode(path: Path) -> list[np.ndarray] | None:
    """The oracle: what OpenCV decodes from the file, without the loader's checks."""
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    out = []
    try:
        while cap.isOpened() and len(out) <= NUM_FRAMES:
            ok, bgr = cap.read()
            if not ok:
                break
            out.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    finally:
        cap.release()
    return out


def _same_pixels(decoded, frames) -> bool:
    """True if ``decoded`` are exactly the recorded frames."""
    return len(decoded) == len(frames) and all(
        np.array_equal(a, b) for a, b in zip(decoded, frames, strict=True)
    )


class _Bytes(bytes):
    """File content with a short repr, so that hypothesis does not print megabytes."""

    def __repr__(self) -> str:
        return f"<{len(self)} bytes>"


# -- Matroska: where the frames' coded bytes are ---------------------------------------------
def _vint(data: bytes, i: int, *, keep_marker: bool) -> tuple[int, int, int]:
    first, n, mask = data[i], 1, 0x80
    while n <= 8 and not first & mask:
        n, mask = n + 1, mask >> 1
    value = first if keep_marker else first & (mask - 1)
    for k in range(1, n):
        value = (value << 8) | data[i + k]
    return value, i + n, n


_CONTAINERS = {0x18538067, 0x1F43B675, 0xA0}  # Segment, Cluster, BlockGroup
_BLOCKS = {0xA3, 0xA1}  # SimpleBlock, Block


def frame_payloads(data: bytes, start: int = 0, end: int | None = None) -> list[tuple[int, int]]:
    """Byte ranges ``[a, b)`` of the coded frames (block bodies after their 4-byte header)."""
    end = len(data) if end is None else end
    out, i = [], start
    while i < end:
        eid, j, _ = _vint(data, i, keep_marker=True)
        size, k, n = _vint(data, j, keep_marker=False)
        if size == (1 << (7 * n)) - 1:  # unknown size: runs to the parent's end
            size = end - k
        if eid in _CONTAINERS:
            out += frame_payloads(data, k, min(k + size, end))
        elif eid in _BLOCKS:
            _, body, _ = _vint(data, k, keep_marker=False)  # track number
            out.append((body + 3, k + size))  # 2 bytes of timecode, 1 of flags
        i = k + size
    return out


def test_payload_parser_finds_one_block_per_frame(recorded):
    path, _ = recorded
    blocks = frame_payloads(path.read_bytes())
    assert len(blocks) == NUM_FRAMES
    assert all(b - a > 1000 for a, b in blocks)


# -- the damage -------------------------------------------------------------------------------
@st.composite
def video_damage(draw, data: bytes, payloads: list[tuple[int, int]]):
    """One damaged copy of ``data``: (kind, bytes). Flips and zeros land in frame payloads."""
    header_end = payloads[0][0]
    kind = draw(st.sampled_from(["flip", "flip-anywhere", "truncate", "zero", "append"]))
    out = bytearray(data)
    if kind in ("flip", "flip-anywhere"):
        for _ in range(draw(st.integers(1, 8))):
            if kind == "flip":
                a, b = payloads[draw(st.integers(0, len(payloads) - 1))]
            else:  # anywhere past the EBML/segment header: counted by the oracle
                a, b = header_end, len(data)
            out[draw(st.integers(a, b - 1))] ^= 1 << draw(st.integers(0, 7))
    elif kind == "truncate":
        out = out[: draw(st.integers(header_end, len(data) - 1))]
    elif kind == "zero":
        a, b = payloads[draw(st.integers(0, len(payloads) - 1))]
        start = draw(st.integers(a, b - 1))
        stop = min(b, start + draw(st.integers(1, 512)))
        hypothesis.assume(any(out[start:stop]))  # zeroing zeros is no damage
        out[start:stop] = bytes(stop - start)
    else:
        out += draw(st.binary(min_size=1, max_size=4096))
    hypothesis.assume(bytes(out) != data)  # an even number of flips of one bit
    return kind, bytes(out)


def test_damaged_videos_are_never_accepted(recorded, tmp_path):
    src, frames = recorded
    data = src.read_bytes()
    payloads = frame_payloads(data)
    path = _copy(src, tmp_path)
    counts = _run_cases(
        video_damage(_Bytes(data), payloads),
        path,
        # A file cut short or appended to must fail even where every frame still decodes.
        lambda: path.stat().st_size == len(data) and _same_pixels(_decode(path), frames),
    )
    print(f"\ndamaged videos: {dict(sorted(counts.items()))}")
    assert counts["rejected"] >= MIN_REAL_DAMAGE


def _run_cases(
    damage, path: Path, equivalent, *, write=Path.write_bytes, examples: int = EXAMPLES
) -> Counter[str]:
    """Loads ``path`` once per damaged copy; returns the outcomes by kind.

    Args:
        damage: Strategy of ``(kind, content)``.
        path: Where each damaged copy is written (with ``write(path, content)``).
        equivalent: Oracle, called when the loader accepts a copy: True if the damage left
            what decodes unchanged (an accepted case is a failure otherwise).
    """
    seed_td = _load(path).transitions
    buffer = _buffer(seed_td)
    good = _undamaged_twin(path)
    counts: Counter[str] = Counter()

    @_settings(max_examples=examples)
    @given(damage=damage)
    def case(damage):
        nonlocal buffer
        kind, content = damage
        write(path, content)
        with _watchdog():
            try:
                _load([good, path], buffer)
            except DemoError as err:
                assert err.path in (path, sidecar_path(path)), err
                _assert_unchanged(buffer, seed_td)
                counts[f"{kind} rejected"] += 1
                counts["rejected"] += 1
                return
            ok = equivalent()
            buffer = _buffer(seed_td)  # extended, rightly or not: start the next case clean
            assert ok, f"{kind} damage accepted"
        counts[f"{kind} equivalent"] += 1

    case()
    return counts


# -- ROS bags -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def bag(recorded, tmp_path_factory):
    """The recording as a sealed bag, and where each image's pixels lie in it."""
    from tissuerl.demos import demo_to_bag

    path = demo_to_bag(recorded[0], tmp_path_factory.mktemp("bag") / "demo.bag")
    data = path.read_bytes()
    spans = []
    for frame in recorded[1]:
        start = data.find(frame.tobytes())
        assert start > 0
        spans.append((start, start + frame.nbytes))
    return path, spans


@st.composite
def bag_damage(draw, data: bytes, spans: list[tuple[int, int]]):
    """Like :func:`video_damage`: flips and zeros in image data, or (counted) anywhere."""
    kind = draw(st.sampled_from(["flip", "flip-anywhere", "truncate", "zero", "append"]))
    out = bytearray(data)
    magic = len(b"#ROSBAG V2.0\n")
    if kind in ("flip", "flip-anywhere"):
        for _ in range(draw(st.integers(1, 8))):
            a, b = (
                spans[draw(st.integers(0, len(spans) - 1))]
                if kind == "flip"
                else (magic, len(data))
            )
            out[draw(st.integers(a, b - 1))] ^= 1 << draw(st.integers(0, 7))
    elif kind == "truncate":
        out = out[: draw(st.integers(magic, len(data) - 1))]
    elif kind == "zero":
        a, b = spans[draw(st.integers(0, len(spans) - 1))]
        start = draw(st.integers(a, b - 1))
        stop = min(b, start + draw(st.integers(1, 512)))
        hypothesis.assume(any(out[start:stop]))
        out[start:stop] = bytes(stop - start)
    else:
        out += draw(st.binary(min_size=1, max_size=4096))
    hypothesis.assume(bytes(out) != data)
    return kind, bytes(out)


def _bag_pixels(path: Path) -> list[np.ndarray]:
    """The oracle: the images as rosbags reads them, without the loader's checks."""
    from rosbags.rosbag1 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    with Reader(path) as reader:
        return [
            np.asarray(store.deserialize_ros1(raw, c.msgtype).data).reshape(SIZE[1], SIZE[0], 3)
            for c, _, raw in reader.messages()
        ]


def test_damaged_bags_are_never_accepted(recorded, bag, tmp_path):
    src, spans = bag
    path = tmp_path / "demo.bag"
    shutil.copy(src, path)
    shutil.copy(sidecar_path(src), sidecar_path(path))

    def equivalent():
        if path.stat().st_size != src.stat().st_size:
            return False
        try:
            return _same_pixels(_bag_pixels(path), recorded[1])
        except Exception:  # the oracle cannot read it: the loader should not have either
            return False

    counts = _run_cases(bag_damage(_Bytes(src.read_bytes()), spans), path, equivalent)
    print(f"\ndamaged bags: {dict(sorted(counts.items()))}")
    assert counts["rejected"] >= MIN_REAL_DAMAGE


# -- sidecars -----------------------------------------------------------------------------------
def _field(path: tuple) -> str:
    """A JSON path as the schema names it: ``classes[0].num_points``, ``layout.tissue[1][0]``."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else part)
    return out


def _paths(value, prefix=()):
    """Every (path, value) under ``value``; ``extra``'s free-form content is left out."""
    if prefix == ("extra",):
        return
    if isinstance(value, dict):
        for k, v in value.items():
            yield (*prefix, k), v
            yield from _paths(v, (*prefix, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield (*prefix, i), v
            yield from _paths(v, (*prefix, i))


def _bad_values(path: tuple, value) -> list:
    """Values that no sidecar may hold where ``value`` is (never a valid alternative)."""
    nan, inf = float("nan"), float("inf")
    wrong = [None, True, 1, nan, "x", [], {}]
    if isinstance(value, bool):
        raise AssertionError(f"no booleans in a sidecar, found one at {path}")
    if isinstance(value, (int, float)):
        pool = [nan, inf, -inf, 10**30, 1e300, -1e300, None, True, False, "1", [1], {}]
        if path[0] not in ("layout", "targets"):  # pixel positions may be negative
            pool += [-1, -0.5]
        if isinstance(value, int):
            pool.append(0.5)
        return pool
    if isinstance(value, str):
        return [None, 1, nan, True, [], {}, "x" * 10_000]
    pool = [v for v in wrong if not isinstance(v, type(value))]
    if path == ("targets",):
        pool.remove(None)  # no targets is allowed
    return pool


def _delete(doc, path):
    parent = doc
    for part in path[:-1]:
        parent = parent[part]
    del parent[path[-1]]


def _put(doc, path, value):
    parent = doc
    for part in path[:-1]:
        parent = parent[part]
    parent[path[-1]] = value


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda kids: (
        st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=8), kids, max_size=4)
    ),
    max_leaves=12,
)


@st.composite
def sidecar_damage(draw, text: str):
    """One damaged sidecar: ``(kind, bytes, what the error must name)``."""
    doc = json.loads(text)
    paths = list(_paths(doc))
    kind = draw(
        st.sampled_from(["document", "delete", "extra field", "bad value", "checksum", "text"])
    )
    named = "field '"
    if kind == "document":
        doc = draw(json_values)
    elif kind == "delete":  # a layout entry is optional: classes left out are labelled by position
        keys = [
            p for p, _ in paths if isinstance(p[-1], str) and not (p[0] == "layout" and len(p) == 2)
        ]
        path = draw(st.sampled_from(keys))
        _delete(doc, path)
        named = f"field '{_field(path)}'"
    elif kind == "extra field":
        objects = [()] + [p for p, v in paths if isinstance(v, dict) and p != ("extra",)]
        where = draw(st.sampled_from(objects))
        key = "x_" + draw(st.text("abcdefghij", min_size=1, max_size=6))
        _put(doc, (*where, key), draw(json_values))
        named = f"field '{_field((*where, key))}'"
    elif kind == "bad value":
        path, value = draw(st.sampled_from(paths))
        _put(doc, path, draw(st.sampled_from(_bad_values(path, value))))
        named = f"field '{_field(path)}'"
    elif kind == "checksum":
        i = draw(st.integers(0, len(doc["checksums"]["frames"]) - 1))
        digest = list(doc["checksums"]["frames"][i])
        j = draw(st.integers(0, 31))
        digest[j] = draw(st.sampled_from([c for c in "0123456789abcdef" if c != digest[j]]))
        doc["checksums"]["frames"][i] = "".join(digest)
        named = f"frame {i} (of"
    if kind != "text":
        return kind, json.dumps(doc).encode(), named
    raw = text.encode()
    how = draw(st.sampled_from(["cut", "garbage", "not utf-8"]))
    if how == "cut":
        raw = raw[: draw(st.integers(0, len(raw) - 1))]
    elif how == "garbage":
        junk = draw(st.binary(min_size=1, max_size=64))
        hypothesis.assume(junk.strip())  # trailing whitespace is still valid JSON
        raw += junk
    else:
        raw = b"\xff" + raw
    return kind, raw, "not valid JSON"


def test_damaged_sidecars_are_never_accepted(recorded, tmp_path):
    path = _copy(recorded[0], tmp_path)
    side = sidecar_path(path)
    seed_td = _load(path).transitions
    buffer = _buffer(seed_td)
    good = _undamaged_twin(path)
    counts: Counter[str] = Counter()

    @_settings(max_examples=EXAMPLES)
    @given(damage=sidecar_damage(side.read_text()))
    def case(damage):
        kind, content, named = damage
        side.write_bytes(content)
        with _watchdog(), pytest.raises(DemoError) as err:
            _load([good, path], buffer)
        assert err.value.path in (path, side), err.value
        assert named in str(err.value), f"{kind}: {err.value} does not name {named}"
        _assert_unchanged(buffer, seed_td)
        counts[kind] += 1

    case()
    print(f"\ndamaged sidecars, all rejected: {dict(sorted(counts.items()))}")
    assert sum(counts.values()) >= MIN_REAL_DAMAGE


# -- deterministic cases ------------------------------------------------------------------------
def test_undamaged_copy_loads_without_warnings(recorded, tmp_path):
    path = _copy(recorded[0], tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        summary = _load(path)
    assert summary.kept == 4


def test_a_flipped_bit_names_the_first_bad_frame(recorded, tmp_path):
    src, _ = recorded
    path = _copy(src, tmp_path)
    data = bytearray(path.read_bytes())
    a, b = frame_payloads(bytes(data))[5]
    data[(a + b) // 2] ^= 0x10
    path.write_bytes(bytes(data))
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
    with pytest.raises(DemoError, match=r"damaged video or sidecar: frame 5 \(of 9\)") as err:
        _load(path, buffer)
    assert err.value.path == path
    assert len(buffer) == 0


def test_appended_garbage_and_truncation_fail_before_decoding(recorded, tmp_path):
    path = _copy(recorded[0], tmp_path)
    data = path.read_bytes()
    path.write_bytes(data + b"\x00garbage")
    with pytest.raises(DemoError, match=f"is {len(data) + 8} bytes but was recorded as"):
        _load(path)
    path.write_bytes(data[:-20])  # inside the cue index: every frame still decodes
    assert _same_pixels(_decode(path), recorded[1])
    with pytest.raises(DemoError, match="truncated, or data appended"):
        _load(path)


def test_file_recorded_before_checksums_loads_with_one_warning(recorded, tmp_path):
    path = _copy(recorded[0], tmp_path)
    side = sidecar_path(path)
    d = json.loads(side.read_text())
    del d["file_bytes"], d["checksums"]
    d["format_version"] = 1
    side.write_text(json.dumps(d))
    with pytest.warns(UnverifiedDemoWarning, match="cannot be detected") as record:
        summary = _load(path)
    assert summary.kept == 4
    assert len(record) == 1 and "\n" not in str(record[0].message)
    assert str(path) in str(record[0].message)


def test_recorder_refuses_a_video_that_does_not_read_back(tmp_path, monkeypatch):
    # As if this FFmpeg build stored frames lossily: the read-back check must catch it.
    import tissuerl.demos.video as video

    real = video.frame_checksum
    calls = iter(range(1_000_000))
    monkeypatch.setattr(video, "frame_checksum", lambda f: real(f) if next(calls) else "0" * 32)
    path = tmp_path / "lossy.mkv"
    rec = DemoRecorder(path, fps=4.0, control_period=0.5, classes=TrackerConfig().classes)
    for i in range(3):
        rec.write(render_scene(*_scene(i), size=SIZE))
    with pytest.raises(DemoError, match="does not read back as written"):
        rec.close()
    assert list(tmp_path.rglob("*.mkv")) == [] and list(tmp_path.rglob("*.json")) == []


def test_a_robot_bag_is_sealed_by_its_sidecar(recorded, tmp_path):
    from tissuerl.demos import BagDemonstration, Demonstration, write_bag, write_sidecar_for_bag

    src, frames = recorded
    bag = tmp_path / "robot.bag"
    write_bag(bag, frames, 4.0, topic="/cam")
    # What a user writes for a bag recorded on the robot: no checksums of their own.
    meta = Demonstration(src).metadata.with_(file_bytes=None, frame_checksums=None)
    write_sidecar_for_bag(bag, meta)
    sealed = BagDemonstration(bag)
    assert sealed.metadata.verifiable and sealed.topic == "/cam"
    assert sealed.metadata.file_bytes == bag.stat().st_size
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _load(bag).kept == 4
    data = bytearray(bag.read_bytes())
    data[data.find(frames[6].tobytes()) + 100] ^= 0x01
    bag.write_bytes(bytes(data))
    with pytest.raises(DemoError, match=r"damaged bag or sidecar: image 6 \(of 9\)"):
        _load(bag)
    # Sealing checks the checksums it is given instead of trusting the bag.
    with pytest.raises(DemoError, match="image 6"):
        write_sidecar_for_bag(bag, Demonstration(src).metadata, topic="/cam")


def test_a_bag_without_checksums_loads_with_a_warning(recorded, tmp_path):
    from tissuerl.demos import Demonstration, write_bag

    src, frames = recorded
    bag = tmp_path / "old.bag"
    write_bag(bag, frames, 4.0, topic="/cam")
    meta = Demonstration(src).metadata
    meta.with_(file_bytes=None, frame_checksums=None, extra={"topic": "/cam"}).write(
        sidecar_path(bag)
    )
    with pytest.warns(UnverifiedDemoWarning, match="seal it with write_sidecar_for_bag"):
        assert _load(bag).kept == 4
