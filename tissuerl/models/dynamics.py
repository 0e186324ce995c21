"""The paper's world model: an MLP from tissue, robot and input to tissue-point velocity."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.modules import MLP

from tissuerl.frames import IMAGE, Frame
from tissuerl.models.normalization import Normalizer

__all__ = ["TissueDynamics", "FusedLayers", "ACTIVATIONS"]

#: Activations the model accepts: name -> (module class, in-place tensor function for planning).
ACTIVATIONS = {
    "relu": (nn.ReLU, torch.relu_),
    "tanh": (nn.Tanh, torch.tanh_),
}

#: ``(weights, biases, activation)``: the network as plain affine layers in pixel units.
FusedLayers = tuple[list[torch.Tensor], list[torch.Tensor], str]


def read_inputs(module: TensorDictModuleBase, tensordict: TensorDictBase) -> list[torch.Tensor]:
    """The module's ``in_keys`` from ``tensordict``, or a ``KeyError`` that names the frame
    (an image-frame model given a camera-frame observation, or the reverse)."""
    missing = [k for k in module.in_keys if k not in tensordict.keys(include_nested=True)]
    if missing:
        raise KeyError(
            f"{type(module).__name__} works in the {module.frame.name} frame and reads "
            f"{module.in_keys}; the input lacks {missing}"
        )
    return [tensordict.get(key) for key in module.in_keys]


class TissueDynamics(TensorDictModuleBase):
    """Tissue-point velocity from (tissue positions, robot positions, robot input).

    The input vector is ``[tissue_px (2P), robot_px (2A), action (2A)]`` (each flattened in
    ``(u, v)`` order), the output the tissue-point velocity in pixels per control period (2P).
    Defaults are the paper's: two hidden layers of 12, ReLU, weights from a normal distribution
    (the paper gives no spread; we use ``1/sqrt(fan_in)`` so raw and normalised inputs both
    start well scaled), zero biases. Optional input/output normalisation lives in buffers and is
    fitted by :class:`~tissuerl.models.DynamicsTrainer` (or :meth:`fit_normalization`).

    As a TensorDict module it reads ``tissue_px``, ``robot_px``, ``action`` and writes the
    predicted next tissue positions to ``out_key`` (default ``("next", "tissue_px")``; use
    ``"tissue_px"`` inside a torchrl ``ModelBasedEnvBase``, whose step reads the root). In
    another ``frame`` (:data:`tissuerl.frames.CAMERA`) the positions have ``D = frame.dim``
    coordinates in its unit, the keys are the frame's (``tissue_mm``, ...) and the sizes are
    ``D P + 2 D A`` in, ``D P`` out.

    Args:
        num_points: number of tissue points P (from the task: ``env.num_points``).
        num_arms: number of wrists A (``env.num_arms``).
        hidden_sizes: widths of the hidden layers.
        activation: ``"relu"`` or ``"tanh"``.
        init_std: standard deviation of the normal weight init; ``None`` is ``1/sqrt(fan_in)``.
        seed: seed for the weight init (a private generator; the global RNG is untouched).
        device: where parameters live.
        out_key: where the predicted next tissue positions go (default: ``("next",
            frame.tissue_key)``).
        frame: the frame of the positions (default: image pixels).
        min_input_scale: ``(positions, action)`` floors on the fitted input scales, in the
            frame's unit (``None``: the data's spread alone). A scale fitted on a narrow
            spread (demonstrations that hardly move the wrists in depth) puts later states
            many standard deviations out, where the network extrapolates wildly.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> model = TissueDynamics(num_points=4, num_arms=2, seed=0)
        >>> td = TensorDict(
        ...     tissue_px=torch.rand(3, 4, 2) * 300,
        ...     robot_px=torch.rand(3, 2, 2) * 300,
        ...     action=torch.zeros(3, 2, 2),
        ...     batch_size=[3],
        ... )
        >>> model(td)["next", "tissue_px"].shape
        torch.Size([3, 4, 2])
    """

    def __init__(
        self,
        num_points: int = 4,
        num_arms: int = 2,
        *,
        hidden_sizes: Sequence[int] = (12, 12),
        activation: str = "relu",
        init_std: float | None = None,
        seed: int | None = None,
        device: torch.device | str | None = None,
        out_key: str | tuple[str, ...] | None = None,
        frame: Frame = IMAGE,
        min_input_scale: tuple[float, float] | None = None,
    ) -> None:
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        if num_points < 1 or num_arms < 1:
            raise ValueError(f"need num_points, num_arms >= 1, got {num_points}, {num_arms}")
        self.num_points = int(num_points)
        self.num_arms = int(num_arms)
        self.hidden_sizes = tuple(int(h) for h in hidden_sizes)
        self.activation = activation
        self.frame = frame
        self.in_keys = [frame.tissue_key, frame.robot_key, "action"]
        self.out_keys = [("next", frame.tissue_key) if out_key is None else out_key]
        d = frame.dim
        self.in_features = d * self.num_points + 2 * d * self.num_arms
        self.out_features = d * self.num_points
        self.net = MLP(
            in_features=self.in_features,
            out_features=self.out_features,
            num_cells=list(self.hidden_sizes),
            activation_class=ACTIVATIONS[activation][0],
        )
        self.input_norm = Normalizer(self.in_features)
        self.output_norm = Normalizer(self.out_features)
        self.min_input_scale = None
        if min_input_scale is not None:
            positions, action = (float(x) for x in min_input_scale)
            if positions < 0 or action < 0:
                raise ValueError(f"min_input_scale must be >= 0, got {min_input_scale}")
            self.min_input_scale = (positions, action)
        self.reset_parameters(init_std=init_std, seed=seed)
        self.to(device)

    @torch.no_grad()
    def reset_parameters(self, *, init_std: float | None = None, seed: int | None = None) -> None:
        """Normal weights (std ``init_std`` or ``1/sqrt(fan_in)``), zero biases."""
        generator = torch.Generator(device="cpu")
        if seed is None:
            generator.seed()
        else:
            generator.manual_seed(seed)
        for layer in self.linear_layers():
            std = init_std if init_std is not None else layer.in_features**-0.5
            # Drawn on the CPU so a seed gives the same weights on every device.
            weight = torch.randn(layer.weight.shape, generator=generator) * std
            layer.weight.copy_(weight)
            layer.bias.zero_()

    def linear_layers(self) -> list[nn.Linear]:
        """The network's affine layers, input first."""
        return [m for m in self.net if isinstance(m, nn.Linear)]

    @property
    def device(self) -> torch.device:
        return self.input_norm.loc.device

    def features(
        self, tissue_px: torch.Tensor, robot_px: torch.Tensor, action: torch.Tensor
    ) -> torch.Tensor:
        """The raw input vector ``[..., D P + 2 D A]`` (in the frame's unit)."""
        lead = tissue_px.shape[:-2]
        return torch.cat(
            [tissue_px.reshape(*lead, -1), robot_px.reshape(*lead, -1), action.reshape(*lead, -1)],
            dim=-1,
        )

    def forward_normalized(self, features: torch.Tensor) -> torch.Tensor:
        """Network output in normalised velocity units, from raw features (for training)."""
        return self.net(self.input_norm(features))

    def velocity(
        self, tissue_px: torch.Tensor, robot_px: torch.Tensor, action: torch.Tensor
    ) -> torch.Tensor:
        """Predicted tissue-point velocity ``[..., P, 2]`` in pixels per control period.

        Args:
            tissue_px: tissue positions, pixels, ``[..., P, 2]``.
            robot_px: wrist positions, pixels, ``[..., A, 2]``.
            action: wrist displacement this period, pixels, ``[..., A, 2]``.
        """
        out = self.output_norm.inverse(
            self.forward_normalized(self.features(tissue_px, robot_px, action))
        )
        return out.reshape(*tissue_px.shape)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tissue, robot, action = read_inputs(self, tensordict)
        velocity = self.velocity(tissue, robot, action)
        tensordict.set(self.out_keys[0], tissue + velocity)
        return tensordict

    @torch.no_grad()
    def fit_normalization(self, features: torch.Tensor, velocity: torch.Tensor) -> None:
        """Fits the input/output normalisers on raw features ``[N, 2P+4A]`` and velocities
        (the input scales no smaller than ``min_input_scale``)."""
        floor = None
        if self.min_input_scale is not None:
            positions, action = self.min_input_scale
            num_positions = self.frame.dim * (self.num_points + self.num_arms)
            floor = torch.full((self.in_features,), action)
            floor[:num_positions] = positions
        self.input_norm.fit(features, floor)
        self.output_norm.fit(velocity.reshape(velocity.shape[0], -1))

    @torch.no_grad()
    def fused_layers(self) -> FusedLayers:
        """The network as affine layers acting on raw pixels, normalisation folded in.

        Planners use this to run thousands of candidates without per-call normalisation:
        ``W1 (x - mu) / s + b1 = (W1 / s) x + (b1 - W1 mu / s)`` and likewise at the output.
        """
        layers = self.linear_layers()
        weights = [layer.weight.detach().clone() for layer in layers]
        biases = [layer.bias.detach().clone() for layer in layers]
        loc, scale = self.input_norm.loc, self.input_norm.scale
        weights[0] = weights[0] / scale
        biases[0] = biases[0] - weights[0] @ loc
        out_loc, out_scale = self.output_norm.loc, self.output_norm.scale
        weights[-1] = weights[-1] * out_scale[:, None]
        biases[-1] = biases[-1] * out_scale + out_loc
        return weights, biases, self.activation
