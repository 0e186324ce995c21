"""Stereo demonstration files in either layout, written and read as ``(left, right)`` pairs.

:class:`StereoRecorder` takes pairs and stores them as its layout says
(:data:`~tissuerl.demos.views.LAYOUTS`): ``"side_by_side"`` joins each pair into one frame of
one :class:`~tissuerl.demos.DemoRecorder` (sidecar format 3); ``"two_files"`` gives each view
a recorder of its own (``X.left.mkv``, ``X.right.mkv``), verifies both before moving either
into place, and writes one sidecar ``X.mkv.json`` (format 4) naming both files. Reading,
:class:`StereoDemonstration` opens either from its sidecar and verifies each file as
:class:`~tissuerl.demos.Demonstration` verifies a single view (size, frame rate, file size,
every frame's checksum); in two files it also checks that the files match each other.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from tissuerl.demos.metadata import DemoError, DemoMetadata, sidecar_path
from tissuerl.demos.video import Demonstration, DemoRecorder
from tissuerl.demos.views import LAYOUTS, VIEWS, StereoInfo, ViewFile, join_views, split_views
from tissuerl.demos.views import view_paths as _view_paths

__all__ = ["StereoDemonstration", "StereoRecorder", "demonstration_path"]


def demonstration_path(path: str | Path) -> Path:
    """The demonstration a path names: itself, or the one whose sidecar it is
    (``X.mkv.json`` -> ``X.mkv``; in the two-file layout ``X.mkv`` is no file of its own)."""
    path = Path(path)
    if path.suffix == ".json" and path.stem.endswith(".mkv"):
        return path.with_name(path.stem)
    return path


class StereoRecorder:
    """Writes stereo pairs to a demonstration in either layout and, on success, its sidecar.

    As :class:`~tissuerl.demos.DemoRecorder`: frames go to hidden temporary files, which are
    read back against their checksums on :meth:`close`; nothing is left behind on an error.

    Args:
        path: The demonstration (``X.mkv``): the video itself side by side; in two files
            the name of its sidecar ``X.mkv.json``, the views going to ``X.left.mkv`` and
            ``X.right.mkv``.
        stereo: The camera (view size, calibration, task, first-frame markers, targets);
            its ``layout`` and ``views`` are the recorder's to fill in.
        layout: ``"side_by_side"`` or ``"two_files"``.
        **kwargs: :class:`~tissuerl.demos.DemoRecorder`'s ``fps``, ``control_period``,
            ``classes``, ``source``, ``extra``.

    Examples:
        >>> with StereoRecorder("demo.mkv", stereo=info, layout="two_files",  # doctest: +SKIP
        ...                     fps=2.0, control_period=0.5, classes=classes) as rec:
        ...     for left, right in pairs:
        ...         rec.write(left, right)
        >>> rec.demonstration.files  # doctest: +SKIP
        [PosixPath('demo.left.mkv'), PosixPath('demo.right.mkv')]
    """

    def __init__(
        self, path: str | Path, *, stereo: StereoInfo, layout: str = "side_by_side", **kwargs: Any
    ) -> None:
        if layout not in LAYOUTS:
            raise ValueError(f"unknown stereo layout {layout!r}; choose one of {LAYOUTS}")
        self.path = Path(path)
        self.layout = layout
        self._stereo = dataclasses.replace(stereo, layout="side_by_side", views=None)
        if layout == "side_by_side":
            self._recorders = {"pair": DemoRecorder(self.path, stereo=self._stereo, **kwargs)}
        else:
            self._recorders = {
                v: DemoRecorder(p, **kwargs) for v, p in _view_paths(self.path).items()
            }
        self.demonstration: StereoDemonstration | None = None

    @property
    def frames_written(self) -> int:
        """Pairs written so far."""
        return next(iter(self._recorders.values())).frames_written

    def write(self, left: np.ndarray, right: np.ndarray) -> None:
        """Appends one pair of ``H x W x 3`` uint8 RGB views (the sidecar's view size)."""
        s = self._stereo
        for name, view in (("left", left), ("right", right)):
            if np.shape(view)[:2] != (s.view_height, s.view_width):
                raise ValueError(
                    f"the {name} view is {np.shape(view)[1]}x{np.shape(view)[0]}, the camera's "
                    f"views are {s.view_width}x{s.view_height}"
                )
        if self.layout == "side_by_side":
            self._recorders["pair"].write(join_views(left, right))
        else:
            self._recorders["left"].write(left)
            self._recorders["right"].write(right)

    def close(self) -> StereoDemonstration:
        """Finishes and verifies the video(s), writes the sidecar, returns the demonstration.

        Raises:
            DemoError: a video does not read back as written (nothing is left behind).
        """
        if self.demonstration is not None:
            return self.demonstration
        if self.layout == "side_by_side":
            meta = self._recorders["pair"].close().metadata
        else:
            try:
                done = {v: r._finish() for v, r in self._recorders.items()}
            except BaseException:
                self.abort()
                raise
            for r in self._recorders.values():
                r._move_into_place()
            views = {
                v: ViewFile(r.path.name, done[v].file_bytes, done[v].frame_checksums)
                for v, r in self._recorders.items()
            }
            meta = done["left"].with_(
                width=2 * self._stereo.view_width,
                file_bytes=None,
                frame_checksums=None,
                stereo=dataclasses.replace(self._stereo, layout="two_files", views=views),
            )
            meta.write(sidecar_path(self.path))
        self.demonstration = StereoDemonstration(self.path, meta)
        return self.demonstration

    def abort(self) -> None:
        """Drops everything recorded so far."""
        for r in self._recorders.values():
            r.abort()

    def __enter__(self) -> StereoRecorder:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


class StereoDemonstration:
    """A recorded stereo demonstration in either layout: its sidecar and video file(s).

    Args:
        path: The demonstration (``X.mkv``; in two files the name its sidecar ``X.mkv.json``
            belongs to) or its sidecar.
        metadata: The sidecar's content; read from disk when None.

    Raises:
        DemoError: the sidecar is missing or malformed, a single-view one, or a video file
            it names is missing.

    Examples:
        >>> demo = StereoDemonstration("demos/stereo_000.mkv")  # doctest: +SKIP
        >>> demo.metadata.stereo.layout, demo.files  # doctest: +SKIP
        ('two_files', [PosixPath('demos/stereo_000.left.mkv'), ...])
        >>> left, right = next(demo.pairs())  # doctest: +SKIP
    """

    def __init__(self, path: str | Path, metadata: DemoMetadata | None = None) -> None:
        self.path = demonstration_path(path)
        side = sidecar_path(self.path)
        if metadata is None:
            if not self.path.exists() and not side.is_file():
                raise DemoError(self.path, "no such file")
            metadata = DemoMetadata.read(side, video=self.path)
        self.metadata = metadata
        s = metadata.stereo
        if s is None:
            raise DemoError(
                self.path,
                "a single-view (2-D) demonstration: its sidecar has no 'stereo' object naming a "
                "calibration; load it with load_demonstrations",
            )
        if s.views is None:
            self._videos = {"pair": Demonstration(self.path, metadata)}
            return
        self._videos = {}
        for v in VIEWS:
            file = s.view_file(v, side)
            if not file.is_file():
                raise DemoError(
                    self.path,
                    f"the {v} view's file {file} (named in {side.name}) is missing: copy it "
                    "beside the sidecar, with the other view's",
                )
            self._videos[v] = Demonstration(file, metadata.view(v))

    def __repr__(self) -> str:
        m = self.metadata
        return (
            f"StereoDemonstration({str(self.path)!r}, {m.stereo.layout}, {m.num_frames} pairs "
            f"of {m.stereo.view_width}x{m.stereo.view_height}, {m.fps:g} fps)"
        )

    @property
    def files(self) -> list[Path]:
        """The video file(s): one side by side, ``[left, right]`` in two files."""
        return [d.path for d in self._videos.values()]

    def check(self) -> None:
        """Checks the video file(s) against the sidecar (size, frame rate) and, in two files,
        against each other (exchanged files, frame size and count), without decoding them.

        Raises:
            DemoError: naming the file and the disagreement.
        """
        if len(self._videos) == 2:
            self._check_pair()
        for d in self._videos.values():
            d.check()

    def _check_pair(self) -> None:
        left, right = self._videos["left"], self._videos["right"]
        sizes = [d.path.stat().st_size for d in (left, right)]
        recorded = [d.metadata.file_bytes for d in (left, right)]
        if sizes == recorded[::-1] and sizes != recorded:
            raise DemoError(
                self.path,
                f"the view files are exchanged: {left.path.name} has the size recorded for the "
                f"right view and {right.path.name} the left's; rename them back",
            )
        shapes = [d.probe()[:3] for d in (left, right)]
        if shapes[0] != shapes[1]:
            (nl, wl, hl), (nr, wr, hr) = shapes
            raise DemoError(
                self.path,
                f"its view files do not match frame for frame: {left.path.name} holds {nl} "
                f"frames of {wl}x{hl}, {right.path.name} {nr} of {wr}x{hr}; both views of a "
                "stereo demonstration come from one recording (copy both again from it)",
            )

    def pairs(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """Decodes the ``(left, right)`` views of every pair, ``H x W x 3`` uint8 RGB, verified
        (each file as :meth:`~tissuerl.demos.Demonstration.frames`), after :meth:`check`.

        Raises:
            DemoError: as :meth:`check`, or a file is truncated, appended to or damaged (the
                message names the file and the first bad frame).
        """
        self.check()
        w = self.metadata.stereo.view_width
        if "pair" in self._videos:
            for frame in self._videos["pair"].frames():
                yield split_views(frame, w)
        else:
            # Each reader raises (naming its file) where it holds more or fewer frames than
            # the sidecar, before zip would.
            yield from zip(
                self._videos["left"].frames(), self._videos["right"].frames(), strict=True
            )
