"""Demonstrations recorded by another camera: the homography into this camera's images.

The paper's LfD assumed the demonstrations' camera is the robot's. When it is not (the
endoscope moved, another room), the tissue plane still appears in both images related by a
homography (:func:`tissuerl.vision.plane_homography`). The pairs that fix it are the markers
of one state of the tissue seen by both cameras: its rest state. A demonstration's sidecar
holds the rest state as its camera saw it (``extra["rest_layout"]``, written by tissuerl's
scripted recorder; for a recording of your own, the markers of a frame of the tissue at rest
before the demonstration), and this camera's view of the same rest state gives the other half.
``load_demonstrations(..., homography=H)`` then maps every tracked position, and so every
action, into this camera's pixels before the transitions are made.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tissuerl.demos.metadata import DemoError, DemoMetadata, sidecar_path

__all__ = ["demo_homography", "homography_error"]


def demo_homography(
    demo: str | Path | DemoMetadata,
    tissue_px: np.ndarray,
    robot_px: np.ndarray,
    *,
    tissue_class: str = "tissue",
    robot_class: str = "robot",
) -> np.ndarray:
    """The homography from a demonstration's images to this camera's.

    Args:
        demo: A demonstration file (its sidecar is read) or its metadata.
        tissue_px: ``[P, 2]`` the tissue points at rest as this camera sees them, pixels
            (a task whose episodes start at rest: its first observation).
        robot_px: ``[A, 2]`` the wrists in the same view.
        tissue_class: The sidecar's colour class of the tissue points.
        robot_class: The sidecar's colour class of the wrists.

    Returns:
        ``[3, 3]`` ``H`` for ``load_demonstrations(..., homography=H)``.

    Raises:
        DemoError: the sidecar has no rest layout (``extra["rest_layout"]``) of a class, or
            its point count differs from this view's.
        ValueError: the points fit no homography (:func:`~tissuerl.vision.plane_homography`).
    """
    from tissuerl.vision import plane_homography

    if isinstance(demo, DemoMetadata):
        meta, where = demo, "the metadata"
    else:
        meta, where = DemoMetadata.read(sidecar_path(demo), video=demo), Path(demo)
    rest = meta.extra.get("rest_layout", {})
    src, dst = [], []
    for name, seen in ((tissue_class, tissue_px), (robot_class, robot_px)):
        seen = np.asarray(seen, np.float64).reshape(-1, 2)
        if name not in rest:
            raise DemoError(
                where,
                f"the sidecar has no rest layout of {name!r} (extra['rest_layout'][{name!r}]: "
                "the markers of the tissue at rest as the demonstration's camera saw them)",
            )
        theirs = np.asarray(rest[name], np.float64).reshape(-1, 2)
        if len(theirs) != len(seen):
            raise DemoError(
                where, f"its rest layout has {len(theirs)} {name!r} markers, this view {len(seen)}"
            )
        src.append(theirs)
        dst.append(seen)
    return plane_homography(np.concatenate(src), np.concatenate(dst))


def homography_error(
    task: str, homography: np.ndarray, *, states: int = 20, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """How far ``homography`` maps markers from where the task's camera sees them, pixels.

    The same physical states in the scene of the task's demonstrations
    (``task_entry(task).demo_config()``) and in the task's own: random wrist placements in the
    demonstrations' workspace, settled, then copied into the task's simulator. Every marker
    (tissue points, then wrists) as the demonstrations' camera sees it is mapped through
    ``homography`` and compared with where MuJoCo's projection by the task's camera puts it.

    Returns:
        ``(mapped, as_recorded)``, each ``[states * (P + A)]``: the distances after the
        mapping and without it (the naive use of the demonstrations).
    """
    from tissuerl.envs import TissueTask, task_entry
    from tissuerl.vision import map_px

    entry = task_entry(task)
    source, seen = TissueTask(entry.demo_config()), TissueTask(entry.config)
    rng = np.random.default_rng(seed)
    ws = source.workspace_px
    mapped, as_recorded = [], []
    try:
        for _ in range(states):
            source.sim.reset()
            source.settle_at(rng.uniform(ws[:, 0], ws[:, 1]))
            seen.sim.set_state(source.sim.get_state())
            for theirs, ours in ((source.sim.tissue_px(), seen.sim.tissue_px()),
                                 (source.sim.wrist_px(), seen.sim.wrist_px())):  # fmt: skip
                mapped.append(np.linalg.norm(map_px(homography, theirs) - ours, axis=-1))
                as_recorded.append(np.linalg.norm(theirs - ours, axis=-1))
    finally:
        source.sim.close()
        seen.sim.close()
    return np.concatenate(mapped), np.concatenate(as_recorded)
