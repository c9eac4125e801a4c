"""Fast numpy inference of the delta-state MLP for the controller: no torch, no autograd.

Contract (docs/interfaces.md): ``FastMLP(weights, biases, input_mean, input_std, output_scale, output_offset,
joint_names, dt)``; weights are (out × in) arrays [W1 (25×12), W2 (25×25), W3 (8×25)]; the input [q, dq, u] is
normalised (x_in − input_mean)/input_std; hidden ReLU; Δ = output_offset + output_scale·tanh(W3 h + b3).

- ``delta(x, u)``, ``step(x, u) = x + delta(x, u)``: x (..., 8), u (..., 4), batched over leading dims.
- ``step_jacobian(x, u) -> (x_next, A = ∂x_next/∂x (identity included), B = ∂x_next/∂u)`` by the chain rule: the
  normalisation is folded into W1, ReLU masks, the derivative of the scaled tanh. Also batched.

The normalisation is folded once at construction (W1' = W1 / std, b1' = b1 − W1' mean) and W1' is split into its
state and command columns, so one call is three small mat-vecs with no concatenation. Agrees with the torch module
to ~1e-15 in float64 (tests assert 1e-9).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from reach_nnmpc.model.mlp import DeltaStateMLP

FloatArray = npt.NDArray[np.float64]

FAST_ACTIVATIONS: tuple[str, ...] = ("relu", "tanh", "softplus")
SOFTPLUS_THRESHOLD = 20.0  # torch.nn.Softplus default: linear above it


def _as_f64(a: npt.ArrayLike, name: str, shape: tuple[int, ...] | None = None) -> FloatArray:
    arr = np.array(a, dtype=np.float64, copy=True)
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains NaN or inf")
    arr.setflags(write=False)
    return arr


def _read_only(a: FloatArray) -> FloatArray:
    out = np.array(a, dtype=np.float64, copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class FoldedWeights:
    """The network exactly as inference evaluates it (``FastMLP.folded``), every array read-only.

    Δ = output_offset + output_scale·tanh(W_L a_(L−1) + b_L), a_l = act(W_l a_(l−1) + b_l), a_0 = [x, u]
    unnormalised: the input normalisation is already folded into W_1 and b_1. The first ``n_state`` columns of W_1
    take the state x = [q, q̇], the remaining ones the command u. Compiled evaluators (``mpc/kernel.py``) read the
    network from here instead of re-deriving the fold.
    """

    weights: tuple[FloatArray, ...]
    """(out × in) per layer, W_1 folded."""
    biases: tuple[FloatArray, ...]
    activation: str
    """Hidden activation: one of ``FAST_ACTIVATIONS`` (softplus is linear above ``SOFTPLUS_THRESHOLD``)."""
    output_scale: FloatArray
    output_offset: FloatArray
    n_state: int


class FastMLP:
    """The delta-state MLP in numpy. Parameters are copied and made read-only."""

    def __init__(
        self,
        weights: Sequence[npt.ArrayLike],
        biases: Sequence[npt.ArrayLike],
        input_mean: npt.ArrayLike,
        input_std: npt.ArrayLike,
        output_scale: npt.ArrayLike,
        output_offset: npt.ArrayLike,
        joint_names: Sequence[str],
        dt: float,
        activation: str = "relu",
    ) -> None:
        if len(weights) < 2 or len(weights) != len(biases):
            raise ValueError(f"need >= 2 layers and one bias per weight, got {len(weights)} / {len(biases)}")
        if activation not in FAST_ACTIVATIONS:
            raise ValueError(f"unknown activation {activation!r}; choose one of {FAST_ACTIVATIONS}")
        self.joint_names: tuple[str, ...] = tuple(joint_names)
        n = len(self.joint_names)
        if n < 1:
            raise ValueError("joint_names is empty")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number, got {dt!r}")
        self.dt = float(dt)
        self.activation = activation
        self.n_joints = n
        self.n_state = 2 * n
        self.n_input = n
        ws: list[FloatArray] = []
        bs: list[FloatArray] = []
        fan_in = 3 * n
        for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
            w_arr = _as_f64(w, f"weights[{i}]")
            if w_arr.ndim != 2 or w_arr.shape[1] != fan_in:
                raise ValueError(f"weights[{i}]: expected (out × {fan_in}), got {w_arr.shape}")
            ws.append(w_arr)
            bs.append(_as_f64(b, f"biases[{i}]", (w_arr.shape[0],)))
            fan_in = w_arr.shape[0]
        if fan_in != 2 * n:
            raise ValueError(f"output layer has {fan_in} outputs, expected {2 * n} for {n} joints")
        self.weights: tuple[FloatArray, ...] = tuple(ws)
        self.biases: tuple[FloatArray, ...] = tuple(bs)
        self.input_mean = _as_f64(input_mean, "input_mean", (3 * n,))
        self.input_std = _as_f64(input_std, "input_std", (3 * n,))
        if np.any(self.input_std <= 0):
            raise ValueError("input_std must be positive")
        self.output_scale = _as_f64(output_scale, "output_scale", (2 * n,))
        self.output_offset = _as_f64(output_offset, "output_offset", (2 * n,))
        # Fold the input normalisation into the first layer and split it into state / command columns.
        w1 = ws[0] / self.input_std[None, :]
        b1 = bs[0] - w1 @ self.input_mean
        self._w1 = np.ascontiguousarray(w1)
        self._w1x = np.ascontiguousarray(w1[:, : 2 * n])
        self._w1u = np.ascontiguousarray(w1[:, 2 * n:])
        self._w1x_t = np.ascontiguousarray(self._w1x.T)
        self._w1u_t = np.ascontiguousarray(self._w1u.T)
        self._b1 = b1
        self._hidden_w = [np.ascontiguousarray(w) for w in ws[1:-1]]
        self._hidden_w_t = [np.ascontiguousarray(w.T) for w in ws[1:-1]]
        self._hidden_b = list(bs[1:-1])
        self._w_out = ws[-1]
        self._w_out_t = np.ascontiguousarray(ws[-1].T)
        self._b_out = bs[-1]
        self._eye = np.eye(2 * n)
        self.folded = FoldedWeights(
            weights=(_read_only(self._w1), *(_read_only(w) for w in ws[1:])),
            biases=(_read_only(b1), *bs[1:]), activation=activation, output_scale=self.output_scale,
            output_offset=self.output_offset, n_state=2 * n)
        """The read-only network as inference evaluates it (normalisation folded into W_1)."""

    # --- construction ------------------------------------------------------------------------------------------
    @classmethod
    def from_module(cls, module: DeltaStateMLP) -> FastMLP:
        """Copy the weights and normalisation out of a torch ``DeltaStateMLP``."""
        layers = module.linear_layers()

        def np64(t: object) -> FloatArray:
            return np.asarray(t.detach().cpu().double().numpy(), dtype=np.float64)  # type: ignore[attr-defined]

        return cls(
            weights=[np64(layer.weight) for layer in layers],
            biases=[np64(layer.bias) for layer in layers],
            input_mean=np64(module.input_mean),
            input_std=np64(module.input_std),
            output_scale=np64(module.output_scale),
            output_offset=np64(module.output_offset),
            joint_names=module.joint_names,
            dt=module.dt,
            activation=module.activation,
        )

    @property
    def hidden(self) -> tuple[int, ...]:
        return tuple(w.shape[0] for w in self.weights[:-1])

    # --- activation --------------------------------------------------------------------------------------------
    def _act(self, h: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(activation(h), activation'(h))."""
        if self.activation == "relu":
            mask = (h > 0.0).astype(np.float64)
            return h * mask, mask
        if self.activation == "tanh":
            t = np.tanh(h)
            return t, 1.0 - t * t
        # softplus with torch's threshold
        lin = h > SOFTPLUS_THRESHOLD
        sp = np.where(lin, h, np.logaddexp(0.0, np.minimum(h, SOFTPLUS_THRESHOLD)))
        sig = np.where(lin, 1.0, 1.0 / (1.0 + np.exp(-np.minimum(h, SOFTPLUS_THRESHOLD))))
        return sp, sig

    def _act_value(self, h: FloatArray) -> FloatArray:
        if self.activation == "relu":
            return np.maximum(h, 0.0)
        return self._act(h)[0]

    # --- inference ---------------------------------------------------------------------------------------------
    def delta(self, x: npt.ArrayLike, u: npt.ArrayLike) -> FloatArray:
        """Δ = [Δq, Δq̇] for x (..., 2n) and u (..., n); leading dims broadcast."""
        x = np.asarray(x, dtype=np.float64)
        u = np.asarray(u, dtype=np.float64)
        h = self._act_value(x @ self._w1x_t + u @ self._w1u_t + self._b1)
        for w_t, b in zip(self._hidden_w_t, self._hidden_b, strict=True):
            h = self._act_value(h @ w_t + b)
        out: FloatArray = self.output_offset + self.output_scale * np.tanh(h @ self._w_out_t + self._b_out)
        return out

    def step(self, x: npt.ArrayLike, u: npt.ArrayLike) -> FloatArray:
        """x_{t+1} = x_t + Δ(x_t, u_t), batched."""
        x = np.asarray(x, dtype=np.float64)
        return x + self.delta(x, u)

    def step_jacobian(self, x: npt.ArrayLike, u: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(x_next (..., 2n), A = ∂x_next/∂x (..., 2n, 2n) incl. the identity, B = ∂x_next/∂u (..., 2n, n)).

        Exact chain rule; at a ReLU kink (pre-activation exactly 0) the derivative taken is 0, like torch's.
        """
        x = np.asarray(x, dtype=np.float64)
        u = np.asarray(u, dtype=np.float64)
        h, d = self._act(x @ self._w1x_t + u @ self._w1u_t + self._b1)
        derivs = [d]
        for w_t, b in zip(self._hidden_w_t, self._hidden_b, strict=True):
            h, d = self._act(h @ w_t + b)
            derivs.append(d)
        t = np.tanh(h @ self._w_out_t + self._b_out)
        x_next: FloatArray = x + self.output_offset + self.output_scale * t
        # Back to front: G = diag(scale·(1−t²)) W_L diag(d_{L−1}) W_{L−1} ... diag(d_1) W1'.
        g = (self.output_scale * (1.0 - t * t))[..., :, None] * self._w_out * derivs[-1][..., None, :]
        for w, d_k in zip(reversed(self._hidden_w), reversed(derivs[:-1]), strict=True):
            g = (g @ w) * d_k[..., None, :]
        a: FloatArray = g @ self._w1x + self._eye
        b_mat: FloatArray = g @ self._w1u
        return x_next, a, b_mat

    def rollout(self, x0: npt.ArrayLike, u_seq: npt.ArrayLike) -> FloatArray:
        """Open-loop states for commands u_seq (..., N, n) from x0 (..., 2n): returns (..., N+1, 2n)."""
        x = np.asarray(x0, dtype=np.float64)
        us = np.asarray(u_seq, dtype=np.float64)
        steps = us.shape[-2]
        out = np.empty((*np.broadcast_shapes(x.shape[:-1], us.shape[:-2]), steps + 1, self.n_state))
        out[..., 0, :] = x
        for k in range(steps):
            x = self.step(x, us[..., k, :])
            out[..., k + 1, :] = x
        return out

    def __repr__(self) -> str:
        return (f"FastMLP(joints={list(self.joint_names)}, hidden={self.hidden}, activation={self.activation!r}, "
                f"dt={self.dt})")
