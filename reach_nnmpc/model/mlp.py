"""The seed paper's delta-state MLP in torch: [q, q̇, u]_t → [Δq, Δq̇]_{t+1}.

Architecture (defaults = the paper): input 3n (n = 4 joints), two hidden layers of 25 with ReLU, a tanh output of
2n scaled to the data::

    x_in  = ([q, q̇, u] − input_mean) / input_std
    Δ     = output_offset + output_scale · tanh(W_L h_{L−1} + b_L)

The normalisation lives in buffers fitted on the training data (``fit_normalisation``), so a saved model carries
it. Everything is float64 so the numpy fast path (``fast.FastMLP``) agrees to 1e-9. No ROS here.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from reach_nnmpc.arm import CONTROLLED_JOINTS

ACTIVATIONS: tuple[str, ...] = ("relu", "tanh", "softplus")
"""Hidden activations that both the torch module and the numpy fast path implement."""

OUTPUT_MARGIN = 1.25
"""output_scale = OUTPUT_MARGIN · max|target − offset| per output, so normalised targets stay in ±0.8 (tanh range)."""

MIN_STD = 1e-6
"""Floor for input_std and output_scale (a constant column must not divide by zero)."""


def make_activation(name: str) -> nn.Module:
    if name == "relu":
        return nn.ReLU()
    if name == "tanh":
        return nn.Tanh()
    if name == "softplus":
        return nn.Softplus()  # beta=1, threshold=20 (FastMLP mirrors the threshold)
    raise ValueError(f"unknown activation {name!r}; choose one of {ACTIVATIONS}")


class DeltaStateMLP(nn.Module):
    """Delta-state MLP. ``forward(inputs)`` takes [q, q̇, u] (..., 3n) and returns Δ = [Δq, Δq̇] (..., 2n)."""

    input_mean: torch.Tensor
    input_std: torch.Tensor
    output_offset: torch.Tensor
    output_scale: torch.Tensor

    def __init__(
        self,
        n_joints: int = 4,
        hidden: Sequence[int] = (25, 25),
        activation: str = "relu",
        joint_names: Sequence[str] | None = None,
        dt: float = 0.05,
    ) -> None:
        super().__init__()
        if n_joints < 1:
            raise ValueError(f"n_joints must be >= 1, got {n_joints}")
        if not hidden or any(int(h) < 1 for h in hidden):
            raise ValueError(f"hidden sizes must be positive, got {tuple(hidden)}")
        if joint_names is None:
            joint_names = CONTROLLED_JOINTS if n_joints == len(CONTROLLED_JOINTS) else [f"joint_{i}" for i in
                                                                                     range(n_joints)]
        if len(joint_names) != n_joints:
            raise ValueError(f"{len(joint_names)} joint names for n_joints={n_joints}")
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        make_activation(activation)  # validates the name
        self.n_joints = int(n_joints)
        self.hidden = tuple(int(h) for h in hidden)
        self.activation = activation
        self.joint_names: tuple[str, ...] = tuple(joint_names)
        self.dt = float(dt)
        n_in, n_out = 3 * self.n_joints, 2 * self.n_joints
        sizes = [n_in, *self.hidden]
        layers: list[nn.Module] = []
        for a, b in itertools.pairwise(sizes):
            layers += [nn.Linear(a, b, dtype=torch.float64), make_activation(activation)]
        self.body = nn.Sequential(*layers)
        self.head = nn.Linear(sizes[-1], n_out, dtype=torch.float64)
        self.register_buffer("input_mean", torch.zeros(n_in, dtype=torch.float64))
        self.register_buffer("input_std", torch.ones(n_in, dtype=torch.float64))
        self.register_buffer("output_offset", torch.zeros(n_out, dtype=torch.float64))
        self.register_buffer("output_scale", torch.ones(n_out, dtype=torch.float64))

    # --- sizes -------------------------------------------------------------------------------------------------
    @property
    def n_inputs(self) -> int:
        return 3 * self.n_joints

    @property
    def n_outputs(self) -> int:
        return 2 * self.n_joints

    def linear_layers(self) -> list[nn.Linear]:
        """The affine layers in order (hidden..., output)."""
        return [m for m in self.body if isinstance(m, nn.Linear)] + [self.head]

    # --- normalisation -----------------------------------------------------------------------------------------
    @torch.no_grad()
    def fit_normalisation(self, inputs: np.ndarray | torch.Tensor, targets: np.ndarray | torch.Tensor) -> None:
        """Fit input mean/std and the output offset/scale on training data (inputs (S, 3n), targets (S, 2n))."""
        x = torch.as_tensor(inputs, dtype=torch.float64).reshape(-1, self.n_inputs)
        y = torch.as_tensor(targets, dtype=torch.float64).reshape(-1, self.n_outputs)
        if x.shape[0] < 2 or x.shape[0] != y.shape[0]:
            raise ValueError(f"need >= 2 paired samples to fit the normalisation, got {x.shape[0]} / {y.shape[0]}")
        self.input_mean.copy_(x.mean(0))
        self.input_std.copy_(x.std(0).clamp_min(MIN_STD))
        offset = y.mean(0)
        self.output_offset.copy_(offset)
        self.output_scale.copy_(((y - offset).abs().amax(0) * OUTPUT_MARGIN).clamp_min(MIN_STD))

    def normalise_inputs(self, inputs: torch.Tensor) -> torch.Tensor:
        return (inputs - self.input_mean) / self.input_std

    def normalise_targets(self, targets: torch.Tensor) -> torch.Tensor:
        """Δ → the tanh-space target (what the loss compares with ``forward_normalised``)."""
        return (targets - self.output_offset) / self.output_scale

    def denormalise_targets(self, normalised: torch.Tensor) -> torch.Tensor:
        return self.output_offset + self.output_scale * normalised

    # --- forward -----------------------------------------------------------------------------------------------
    def forward_normalised(self, inputs: torch.Tensor) -> torch.Tensor:
        """tanh(z) in (−1, 1): the output before the data scaling. The training loss is MSE on this."""
        return torch.tanh(self.head(self.body(self.normalise_inputs(inputs))))

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        return self.denormalise_targets(self.forward_normalised(inputs))

    def delta(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Δ for state x = [q, q̇] (..., 2n) and command u (..., n)."""
        return self.forward(torch.cat([x, u], dim=-1))

    def step(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """x_{t+1} = x_t + Δ."""
        return x + self.delta(x, u)

    def extra_repr(self) -> str:
        return (f"n_joints={self.n_joints}, hidden={self.hidden}, activation={self.activation!r}, "
                f"joints={list(self.joint_names)}, dt={self.dt}")
