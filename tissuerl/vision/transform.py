"""A TorchRL transform that observes an env through its camera: ``pixels`` -> marker positions."""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Composite, Unbounded
from torchrl.envs.transforms import Transform

from tissuerl.vision.config import TrackerConfig
from tissuerl.vision.tracker import MarkerTracker

__all__ = ["VisionTransform", "tracking_specs"]

ExpectedFrom = str | Mapping[str, np.ndarray] | Callable[[TensorDictBase], Mapping] | None


def tracking_specs(
    config: TrackerConfig, batch: tuple[int, ...] | torch.Size = (), device=None
) -> dict:
    """Specs of what tracking adds to an observation, for every colour class ``c``.

    ``c_px`` ``[*B, N, 2]`` float32 pixels, ``c_found`` ``[*B, N]`` bool, and ``tracking_ok``
    ``[*B, 1]`` bool: the keys of :class:`VisionTransform` and of any env that tracks markers
    itself (a robot's camera), so both declare the same spec.
    """
    out = {}
    for c in config.classes:
        n = c.num_points
        out[f"{c.name}_px"] = Unbounded(shape=(*batch, n, 2), dtype=torch.float32, device=device)
        out[f"{c.name}_found"] = Binary(n=n, shape=(*batch, n), dtype=torch.bool, device=device)
    out["tracking_ok"] = Binary(n=1, shape=(*batch, 1), dtype=torch.bool, device=device)
    return out


class VisionTransform(Transform):
    """Replaces state-derived marker positions with what a :class:`MarkerTracker` sees.

    Reads ``pixels`` ([*B, H, W, 3] uint8 RGB) and writes, for every colour class ``c`` of
    the tracker configuration (by default ``tissue`` and ``robot``): ``c_px`` [*B, N, 2]
    float32 filtered positions in pixels, ``c_found`` [*B, N] bool (detected in this frame),
    and ``tracking_ok`` [*B, 1] bool (no point lost). Existing ``tissue_px``/``robot_px``
    entries (an env's exact projection) are overwritten, so planners and models see the
    same keys whatever the observation source. On env reset the trackers are reset and the
    first frame is labelled against the expected layout.

    Args:
        config: Tracker settings. ``None``: the default green/blue classes with point
            counts read from the parent env's ``tissue_px``/``robot_px`` specs (4 and 2 when
            the env has none).
        expected_from: Where the first frame's layout comes from. ``"state"``: the
            ``c_px`` entries of the reset tensordict, before they are overwritten (a
            simulator's exact projection); a mapping ``{class: [N, 2] array}``: a fixed
            layout (e.g. from the task configuration on a real robot); a callable
            ``(tensordict_reset) -> mapping``; ``None``: raster order of the first frame.
        in_key: Key of the RGB frames.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from tissuerl.envs import TissueEnv
        >>> env = TransformedEnv(TissueEnv(from_pixels=True, seed=0), VisionTransform())
        >>> td = env.reset()
        >>> td["tissue_px"].shape, td["tissue_found"].all().item(), td["tracking_ok"]
        (torch.Size([4, 2]), True, tensor([True]))
    """

    def __init__(
        self,
        config: TrackerConfig | None = None,
        *,
        expected_from: ExpectedFrom = "state",
        in_key: str = "pixels",
    ) -> None:
        if isinstance(expected_from, str) and expected_from != "state":
            raise ValueError(
                f"expected_from must be 'state', a mapping, a callable or None, "
                f"got {expected_from!r}"
            )
        super().__init__(in_keys=[in_key], out_keys=self._keys_for(config or TrackerConfig()))
        self._given_config = config
        self._config = config
        self.expected_from = expected_from
        self._trackers: list[MarkerTracker] = []  # one per env of the batch
        self._last: list = []  # last TrackResult per env of the batch

    @staticmethod
    def _keys_for(config: TrackerConfig) -> list[str]:
        keys = []
        for c in config.classes:
            keys += [f"{c.name}_px", f"{c.name}_found"]
        return [*keys, "tracking_ok"]

    @property
    def config(self) -> TrackerConfig:
        """The tracker configuration in use (counts resolved from the parent env)."""
        if self._config is None:
            self._config = self._infer_config(self._parent_observation_spec())
        return self._config

    def _parent_observation_spec(self) -> Composite | None:
        parent = self.parent
        return None if parent is None else parent.observation_spec

    def _infer_config(self, spec: Composite | None) -> TrackerConfig:
        if self._given_config is not None:
            return self._given_config
        counts = {}
        for name in ("tissue", "robot"):
            if spec is not None and f"{name}_px" in spec:
                counts[name] = int(spec[f"{name}_px"].shape[-2])
        return TrackerConfig.for_counts(counts.get("tissue", 4), counts.get("robot", 2))

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        if self.in_keys[0] not in observation_spec:
            raise KeyError(
                f"VisionTransform reads {self.in_keys[0]!r}, which the env does not "
                "observe; build the env with from_pixels=True (or pass in_key=...)"
            )
        if self._config is None:
            self._config = self._infer_config(observation_spec)
            self.out_keys = self._keys_for(self._config)
        pix = observation_spec[self.in_keys[0]]
        for key, spec in tracking_specs(self._config, pix.shape[:-3], pix.device).items():
            observation_spec[key] = spec
        return observation_spec

    def _expected(self, td: TensorDictBase, index: int) -> dict | None:
        src = self.expected_from
        if src is None:
            return None
        if src == "state":
            out = {}
            for c in self.config.classes:
                v = td.get(f"{c.name}_px", None)
                if v is not None:
                    out[c.name] = v.reshape(-1, c.num_points, 2)[index].detach().cpu().numpy()
            return out
        if callable(src):
            src = src(td)
        out = {}
        for name, v in src.items():
            a = v.detach().cpu().numpy() if isinstance(v, torch.Tensor) else np.asarray(v)
            out[name] = a.reshape(-1, *a.shape[-2:])[index] if a.ndim > 2 else a
        return out

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        pixels = tensordict_reset.get(self.in_keys[0], None)
        if pixels is None:
            raise KeyError(f"VisionTransform: no {self.in_keys[0]!r} in the reset tensordict")
        batch = tuple(pixels.shape[:-3])
        count = int(np.prod(batch)) if batch else 1
        mask = tensordict.get("_reset", None) if tensordict is not None else None
        if len(self._trackers) != count:
            self._trackers = [MarkerTracker(self.config) for _ in range(count)]
            self._last = [None] * count
            mask = None
        which = (
            range(count)
            if mask is None
            else np.flatnonzero(mask.reshape(count, -1).any(-1).cpu().numpy())
        )
        for i in which:
            self._trackers[int(i)].reset(expected=self._expected(tensordict_reset, int(i)))
        # Only the envs that were reset see a new frame in a partial reset.
        return self._track(tensordict_reset, only=None if mask is None else set(map(int, which)))

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._track(next_tensordict)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Tracks the frames of a tensordict outside an env (consecutive calls are
        consecutive frames)."""
        return self._track(tensordict)

    def _track(self, td: TensorDictBase, only: set[int] | None = None) -> TensorDictBase:
        pixels = td.get(self.in_keys[0])
        batch = tuple(pixels.shape[:-3])
        count = int(np.prod(batch)) if batch else 1
        if len(self._trackers) != count:
            self._trackers = [MarkerTracker(self.config) for _ in range(count)]
            self._last = [None] * count
        frames = pixels.detach().cpu().reshape(count, *pixels.shape[-3:]).numpy()
        classes = self.config.classes
        pos = {c.name: np.full((count, c.num_points, 2), np.nan, np.float32) for c in classes}
        found = {c.name: np.zeros((count, c.num_points), bool) for c in classes}
        ok = np.zeros((count, 1), bool)
        for i in range(count):
            if only is None or i in only:
                self._last[i] = self._trackers[i].track(frames[i])
            # In a partial reset the envs that were not reset report their last result.
            res = self._last[i]
            if res is None:
                continue
            for c in classes:
                pos[c.name][i] = res.positions[c.name]
                found[c.name][i] = res.found[c.name]
            ok[i, 0] = res.tracking_ok
        dev = pixels.device
        for c in classes:
            n = c.num_points
            td.set(f"{c.name}_px", torch.from_numpy(pos[c.name]).reshape(*batch, n, 2).to(dev))
            td.set(f"{c.name}_found", torch.from_numpy(found[c.name]).reshape(*batch, n).to(dev))
        td.set("tracking_ok", torch.from_numpy(ok).reshape(*batch, 1).to(dev))
        return td
