"""A calibrated stereo pair in OpenCV's form: intrinsics, extrinsics, triangulation, projection.

Frames and units: pixels ``(u, v)`` = (column, row), origin top-left, pixel centres at integer
coordinates (as the tracker's centroids). 3-D positions are **millimetres in the left
camera's OpenCV frame**: x right, y down, z forward along the optical axis. The right camera
sees ``X_right = R @ X_left + T`` (``T`` in millimetres), exactly what
``cv2.stereoCalibrate`` returns when its board is measured in millimetres.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "CalibrationError",
    "StereoCalibration",
    "opencv_pose_from_mujoco",
    "project",
    "triangulate",
]

_FORMAT = "tissuerl.stereo_calibration"
_VERSION = 1
_DIST_LENGTHS = (4, 5, 8, 12, 14)  # the lengths cv2.undistortPoints accepts
_ARRAYS = ("K_left", "dist_left", "K_right", "dist_right", "R", "T")
View = Literal["left", "right"]


class CalibrationError(ValueError):
    """Raised for a calibration that cannot describe a stereo pair, or a file that holds none."""


def _matrix(name: str, value: ArrayLike, shape: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise CalibrationError(f"{name} must be a numeric array of shape {shape}: {e}") from None
    if arr.shape != shape:
        raise CalibrationError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise CalibrationError(f"{name} must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def _intrinsics(name: str, value: ArrayLike) -> np.ndarray:
    K = _matrix(name, value, (3, 3))
    if not np.allclose(K[2], (0.0, 0.0, 1.0)) or K[1, 0] != 0.0:
        raise CalibrationError(
            f"{name} must be a camera matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got "
            f"{K.tolist()}"
        )
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise CalibrationError(
            f"{name} is not invertible: its focal lengths fx = {K[0, 0]}, fy = {K[1, 1]} must "
            "be positive pixels (0.5 * height / tan(fovy / 2) for a pinhole of vertical "
            "field of view fovy)"
        )
    return K


def _distortion(name: str, value: ArrayLike | None) -> np.ndarray:
    if value is None:
        value = np.zeros(5)
    arr = np.array(value, dtype=np.float64).reshape(-1)
    if len(arr) not in _DIST_LENGTHS:
        raise CalibrationError(
            f"{name} must hold OpenCV's (k1, k2, p1, p2[, k3[, ...]]): 4, 5, 8, 12 or 14 "
            f"numbers, got {len(arr)}"
        )
    return _matrix(name, arr, arr.shape)


@dataclass(frozen=True, eq=False)
class StereoCalibration:
    """Intrinsics and extrinsics of a stereo pair, as ``cv2.stereoCalibrate`` gives them.

    Args:
        K_left: [3, 3] left camera matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``, pixels.
        dist_left: Left distortion coefficients in OpenCV's order ``(k1, k2, p1, p2, k3)``
            (4, 5, 8, 12 or 14 numbers); zeros for a pinhole.
        K_right: [3, 3] right camera matrix, pixels.
        dist_right: Right distortion coefficients.
        R: [3, 3] rotation of the right camera from the left: ``X_right = R @ X_left + T``.
        T: [3] translation of the same map, **millimetres** (for a side-by-side pair with the
            right camera to the left camera's +x, ``T = (-baseline, 0, 0)``).
        image_size: ``(width, height)`` of both cameras' images, pixels.

    Raises:
        CalibrationError: a matrix of the wrong shape or not finite, a camera matrix that is
            not invertible, a ``R`` that is not a rotation, a zero baseline or a bad size.

    Examples:
        >>> import numpy as np
        >>> K = np.array([[580.0, 0, 321.5], [0, 580.0, 240.5], [0, 0, 1]])
        >>> cal = StereoCalibration(K, None, K, None, np.eye(3), (-8.0, 0, 0), (644, 482))
        >>> X = np.array([[5.0, -3.0, 120.0]])  # mm, left camera frame
        >>> np.round(triangulate(cal, project(cal, X, "left"), project(cal, X, "right")), 9)
        array([[  5.,  -3., 120.]])
    """

    K_left: np.ndarray
    dist_left: np.ndarray
    K_right: np.ndarray
    dist_right: np.ndarray
    R: np.ndarray
    T: np.ndarray
    image_size: tuple[int, int]

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "K_left", _intrinsics("K_left", self.K_left))
        put(self, "K_right", _intrinsics("K_right", self.K_right))
        put(self, "dist_left", _distortion("dist_left", self.dist_left))
        put(self, "dist_right", _distortion("dist_right", self.dist_right))
        R = _matrix("R", self.R, (3, 3))
        if not (np.allclose(R @ R.T, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0):
            raise CalibrationError(
                f"R must be a rotation matrix (orthonormal, det +1), got {R.tolist()}; pass "
                "cv2.Rodrigues(rvec)[0] for a rotation vector"
            )
        put(self, "R", R)
        T = _matrix("T", np.reshape(self.T, -1) if np.size(self.T) == 3 else self.T, (3,))
        if not np.linalg.norm(T) > 1e-9:
            raise CalibrationError("T is zero: the two cameras must be apart (baseline > 0 mm)")
        put(self, "T", T)
        try:
            w, h = (int(x) for x in self.image_size)
        except (TypeError, ValueError):
            raise CalibrationError(
                f"image_size must be (width, height) pixels, got {self.image_size!r}"
            ) from None
        if w <= 0 or h <= 0 or (w, h) != tuple(self.image_size):
            raise CalibrationError(
                f"image_size must be two positive integers, got {self.image_size}"
            )
        put(self, "image_size", (w, h))
        P_right = self.K_right @ np.hstack([R, T[:, None]])
        put(self, "_P_left", self.K_left @ np.hstack([np.eye(3), np.zeros((3, 1))]))
        put(self, "_P_right", P_right)
        tx = np.array([[0.0, -T[2], T[1]], [T[2], 0.0, -T[0]], [-T[1], T[0], 0.0]])
        F = np.linalg.inv(self.K_right).T @ tx @ R @ np.linalg.inv(self.K_left)
        put(self, "_F", F / np.abs(F).max())
        put(self, "_rvec_right", cv2.Rodrigues(R)[0])
        put(self, "_distorted", bool(self.dist_left.any() or self.dist_right.any()))

    # -- derived -------------------------------------------------------------------------
    @property
    def P_left(self) -> np.ndarray:
        """[3, 4] left projection matrix ``K_left [I | 0]`` (pixels from mm)."""
        return self._P_left

    @property
    def P_right(self) -> np.ndarray:
        """[3, 4] right projection matrix ``K_right [R | T]`` (pixels from mm)."""
        return self._P_right

    @property
    def F(self) -> np.ndarray:
        """[3, 3] fundamental matrix of undistorted pixels: ``x_right^T F x_left = 0``."""
        return self._F

    @property
    def baseline_mm(self) -> float:
        """Distance between the two optical centres, millimetres."""
        return float(np.linalg.norm(self.T))

    @property
    def has_distortion(self) -> bool:
        """Whether either camera has nonzero distortion coefficients."""
        return self._distorted

    def K(self, view: View) -> np.ndarray:
        """The camera matrix of ``view`` (``"left"`` or ``"right"``)."""
        return self.K_left if _view(view) == "left" else self.K_right

    def dist(self, view: View) -> np.ndarray:
        """The distortion coefficients of ``view``."""
        return self.dist_left if _view(view) == "left" else self.dist_right

    def undistort(self, px: np.ndarray, view: View) -> np.ndarray:
        """[N, 2] pixels of ``view`` moved to where a distortion-free camera with the same
        ``K`` would see them (``cv2.undistortPoints`` with ``P = K``); unchanged without
        distortion. NaN rows stay NaN."""
        px = np.asarray(px, np.float64)
        if not self._distorted or len(px) == 0:
            return px
        K, d = self.K(view), self.dist(view)
        out = np.full_like(px, np.nan)
        ok = np.isfinite(px).all(axis=1)
        if ok.any():
            out[ok] = _undistort(px[ok].reshape(-1, 1, 2), K, d).reshape(-1, 2)
        return out

    def epipolar_distance(
        self, px_left: np.ndarray, px_right: np.ndarray, all_pairs: bool = False
    ) -> np.ndarray:
        """Distance of right pixels from the epipolar lines of left pixels, in undistorted
        pixels of the right image (the lines ``cv2.computeCorrespondEpilines`` gives for
        :attr:`F`). For a rectified pair it is the difference of rows.

        Args:
            px_left: [N, 2] left pixels.
            px_right: [N, 2] right pixels (or [M, 2] with ``all_pairs``).
            all_pairs: Return the [N, M] distances of every right pixel from every left
                pixel's line, instead of the [N] distances of row-wise pairs.
        """
        left = self.undistort(px_left, "left")
        right = self.undistort(px_right, "right")
        F = self.F
        a = F[0, 0] * left[:, 0] + F[0, 1] * left[:, 1] + F[0, 2]
        b = F[1, 0] * left[:, 0] + F[1, 1] * left[:, 1] + F[1, 2]
        c = F[2, 0] * left[:, 0] + F[2, 1] * left[:, 1] + F[2, 2]
        norm = np.sqrt(a * a + b * b)
        if all_pairs:
            a, b, c, norm = a[:, None], b[:, None], c[:, None], norm[:, None]
            return np.abs(a * right[None, :, 0] + b * right[None, :, 1] + c) / norm
        if right.shape != left.shape:
            raise ValueError(f"row-wise pairs need equal shapes, got {left.shape}, {right.shape}")
        return np.abs(a * right[:, 0] + b * right[:, 1] + c) / norm

    # -- construction --------------------------------------------------------------------
    @classmethod
    def from_poses(
        cls,
        K_left: ArrayLike,
        R_left: ArrayLike,
        t_left: ArrayLike,
        K_right: ArrayLike,
        R_right: ArrayLike,
        t_right: ArrayLike,
        image_size: tuple[int, int],
        unit_m_to_mm: bool = True,
        dist_left: ArrayLike | None = None,
        dist_right: ArrayLike | None = None,
    ) -> StereoCalibration:
        """The calibration of two cameras of known world poses, the left one as reference.

        Args:
            K_left: [3, 3] left camera matrix, pixels.
            R_left: [3, 3] world-to-left-camera rotation, OpenCV axes (x right, y down,
                z forward): ``X_left = R_left @ X_world + t_left``.
            t_left: [3] world-to-left-camera translation, metres (millimetres if
                ``unit_m_to_mm`` is False).
            K_right: [3, 3] right camera matrix, pixels.
            R_right: [3, 3] world-to-right-camera rotation, OpenCV axes.
            t_right: [3] world-to-right-camera translation, same unit as ``t_left``.
            image_size: ``(width, height)``, pixels.
            unit_m_to_mm: Scale the translations from metres to millimetres.
            dist_left: Left distortion coefficients (default zeros).
            dist_right: Right distortion coefficients (default zeros).
        """
        Rl = _matrix("R_left", R_left, (3, 3))
        Rr = _matrix("R_right", R_right, (3, 3))
        tl = _matrix("t_left", np.reshape(t_left, -1), (3,))
        tr = _matrix("t_right", np.reshape(t_right, -1), (3,))
        R = Rr @ Rl.T
        T = (tr - R @ tl) * (1000.0 if unit_m_to_mm else 1.0)
        return cls(K_left, dist_left, K_right, dist_right, R, T, image_size)

    # -- files ---------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A JSON-able description (lists of floats), e.g. for a demonstration's sidecar."""
        out: dict[str, Any] = {"format": _FORMAT, "version": _VERSION, "T_unit": "mm"}
        for name in _ARRAYS:
            out[name] = getattr(self, name).tolist()
        out["image_size"] = list(self.image_size)
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StereoCalibration:
        """The inverse of :meth:`to_dict`.

        Raises:
            CalibrationError: a key is missing or unknown, or the values do not validate.
        """
        if not isinstance(d, dict):
            raise CalibrationError(f"a stereo calibration is a dict, got {type(d).__name__}")
        if d.get("format", _FORMAT) != _FORMAT or d.get("version", _VERSION) != _VERSION:
            raise CalibrationError(
                f"not a {_FORMAT} version {_VERSION} description: format "
                f"{d.get('format')!r}, version {d.get('version')!r}"
            )
        if d.get("T_unit", "mm") != "mm":
            raise CalibrationError(f"T must be in mm, the description says {d['T_unit']!r}")
        need = {*_ARRAYS, "image_size"}
        missing = need - set(d)
        unknown = set(d) - need - {"format", "version", "T_unit"}
        if missing or unknown:
            raise CalibrationError(
                f"stereo calibration keys: missing {sorted(missing)}, unknown {sorted(unknown)}"
            )
        return cls(*(d[name] for name in _ARRAYS), image_size=tuple(d["image_size"]))

    def save(self, path: str | Path) -> Path:
        """Writes the calibration: ``.json`` as :meth:`to_dict`, ``.yaml``/``.yml``/``.xml``
        with ``cv2.FileStorage`` (the matrices under their names here, readable by OpenCV
        programs). Returns the path."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".json":
            path.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
            return path
        if suffix not in (".yaml", ".yml", ".xml"):
            raise CalibrationError(f"save: use a .json, .yaml, .yml or .xml path, got {path.name}")
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
        try:
            fs.write("format", _FORMAT)
            fs.write("version", _VERSION)
            fs.write("image_width", self.image_size[0])
            fs.write("image_height", self.image_size[1])
            for name in _ARRAYS:
                arr = getattr(self, name)
                fs.write(name, arr.reshape(-1, 1) if arr.ndim == 1 else arr)
            fs.write("T_unit", "mm")
        finally:
            fs.release()
        return path

    @classmethod
    def load(cls, path: str | Path) -> StereoCalibration:
        """Reads a file written by :meth:`save` (by its suffix). A YAML/XML file may also use
        OpenCV's sample names ``M1, D1, M2, D2`` for the intrinsics.

        Raises:
            CalibrationError: the file is missing, unreadable or incomplete.
        """
        path = Path(path)
        if not path.is_file():
            raise CalibrationError(f"no calibration file at {path}")
        if path.suffix.lower() == ".json":
            try:
                return cls.from_dict(json.loads(path.read_text()))
            except json.JSONDecodeError as e:
                raise CalibrationError(f"{path} is not JSON: {e}") from None
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        try:
            if not fs.isOpened():
                raise CalibrationError(f"cv2.FileStorage cannot read {path}")
            aliases = {"K_left": "M1", "dist_left": "D1", "K_right": "M2", "dist_right": "D2"}
            values = {}
            for name in _ARRAYS:
                node = fs.getNode(name)
                if node.empty() and name in aliases:
                    node = fs.getNode(aliases[name])
                mat = None if node.empty() else node.mat()
                if mat is None:
                    raise CalibrationError(f"{path} has no matrix {name!r}")
                values[name] = mat.reshape(-1) if name.startswith(("dist", "T")) else mat
            w, h = fs.getNode("image_width"), fs.getNode("image_height")
            if w.empty() or h.empty():
                raise CalibrationError(f"{path} has no image_width / image_height")
            unit = fs.getNode("T_unit")
            if not unit.empty() and unit.string() != "mm":
                raise CalibrationError(f"{path}: T must be in mm, the file says {unit.string()!r}")
            size = (int(w.real()), int(h.real()))
        finally:
            fs.release()
        return cls(*(values[n] for n in _ARRAYS), image_size=size)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, StereoCalibration):
            return NotImplemented
        return self.image_size == other.image_size and all(
            np.array_equal(getattr(self, n), getattr(other, n)) for n in _ARRAYS
        )

    __hash__ = None  # type: ignore[assignment]  # holds arrays


# OpenCV's default stops undistortion after 5 fixed-point steps: ~1e-3 px off near the edge
# of a frame with moderate distortion. These steps reach ~1e-9 px.
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)


def _undistort(px: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """``cv2.undistortPoints`` back into pixels of ``K`` with tight iteration criteria
    (OpenCV 5 takes them as an argument, OpenCV 4 through ``undistortPointsIter``)."""
    if hasattr(cv2, "undistortPointsIter"):
        return cv2.undistortPointsIter(px, K, dist, None, K, _UNDISTORT_CRITERIA)
    return cv2.undistortPoints(px, K, dist, None, None, K, _UNDISTORT_CRITERIA)


def _view(view: str) -> str:
    if view not in ("left", "right"):
        raise ValueError(f"view must be 'left' or 'right', got {view!r}")
    return view


def _points(name: str, value: ArrayLike, width: int) -> np.ndarray:
    arr = np.asarray(value, np.float64)
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"{name} must be an [N, {width}] array, got shape {arr.shape}")
    return arr


def triangulate(
    calibration: StereoCalibration, px_left: ArrayLike, px_right: ArrayLike
) -> np.ndarray:
    """3-D points from their pixels in both views (``cv2.triangulatePoints``, linear DLT).

    Pixels are undistorted first (``cv2.undistortPoints``) when the calibration has
    distortion.

    Args:
        calibration: The stereo pair.
        px_left: [N, 2] ``(u, v)`` in the left image, pixels; NaN for a point not seen.
        px_right: [N, 2] the same points in the right image, pixels.

    Returns:
        [N, 3] float64 positions, millimetres in the left camera's OpenCV frame; NaN rows
        where either view lacks the point.

    Raises:
        ValueError: the arrays are not both [N, 2].
    """
    left = _points("px_left", px_left, 2)
    right = _points("px_right", px_right, 2)
    if left.shape != right.shape:
        raise ValueError(
            f"px_left and px_right must have the same shape, got {left.shape} and {right.shape}"
        )
    out = np.full((len(left), 3), np.nan)
    ok = np.isfinite(left).all(axis=1) & np.isfinite(right).all(axis=1)
    if not ok.any():
        return out
    lu = calibration.undistort(left[ok], "left")
    ru = calibration.undistort(right[ok], "right")
    X = cv2.triangulatePoints(calibration.P_left, calibration.P_right, lu.T, ru.T)
    with np.errstate(divide="ignore", invalid="ignore"):
        out[ok] = (X[:3] / X[3]).T
    return out


def project(calibration: StereoCalibration, mm: ArrayLike, view: View) -> np.ndarray:
    """Pixels of 3-D points in one view, distortion included (``cv2.projectPoints``).

    Args:
        calibration: The stereo pair.
        mm: [N, 3] positions, millimetres in the left camera's OpenCV frame.
        view: ``"left"`` or ``"right"``.

    Returns:
        [N, 2] float64 ``(u, v)``, pixels; NaN rows for NaN points and for points not in
        front of that camera.
    """
    pts = _points("mm", mm, 3)
    out = np.full((len(pts), 2), np.nan)
    if _view(view) == "left":
        rvec, tvec = np.zeros(3), np.zeros(3)
        depth = pts[:, 2]
    else:
        rvec, tvec = calibration._rvec_right, calibration.T
        depth = pts @ calibration.R[2] + calibration.T[2]
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(pts).all(axis=1) & (depth > 0)
    if ok.any():
        px, _ = cv2.projectPoints(
            pts[ok].reshape(-1, 1, 3), rvec, tvec, calibration.K(view), calibration.dist(view)
        )
        out[ok] = px.reshape(-1, 2)
    return out


def opencv_pose_from_mujoco(
    cam_xpos: ArrayLike, cam_xmat: ArrayLike, fovy_deg: float, image_size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A MuJoCo camera as OpenCV's ``K`` and world-to-camera ``(R, t)``.

    MuJoCo cameras look along their own -z with +y up in the image; OpenCV's look along +z
    with +y down, so the axes are MuJoCo's ``(x, -y, -z)``. The focal length follows from the
    vertical field of view, ``0.5 * h / tan(fovy / 2)`` (square pixels), and the principal
    point is ``(w / 2 - 0.5, h / 2 - 0.5)`` with pixel centres at integers.

    Args:
        cam_xpos: [3] camera centre in the world, metres (``data.cam_xpos[i]``).
        cam_xmat: [9] or [3, 3] camera-to-world rotation (``data.cam_xmat[i]``).
        fovy_deg: Vertical field of view, degrees (``model.cam_fovy[i]``).
        image_size: ``(width, height)`` of the rendered image, pixels.

    Returns:
        ``(K [3, 3] pixels, R [3, 3], t [3] metres)`` with ``X_cam = R @ X_world + t``.
    """
    w, h = image_size
    f = 0.5 * h / math.tan(math.radians(fovy_deg) / 2)
    K = np.array([[f, 0.0, w / 2 - 0.5], [0.0, f, h / 2 - 0.5], [0.0, 0.0, 1.0]])
    cam_to_world = np.asarray(cam_xmat, np.float64).reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
    R = cam_to_world.T
    t = -R @ np.asarray(cam_xpos, np.float64).reshape(3)
    return K, R, t
