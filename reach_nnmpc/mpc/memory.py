"""``ControllerMemory``: everything the NNMPC carries from one solve to the next, in one public dataclass.

A solve is a function of (this memory, the solve's inputs q, q̇, r_q, r_q̇, now, the configuration, the model): the
controller's ``snapshot()`` returns a deep copy of it and ``restore()`` loads one, so a recording of the memory
before each solve lets a replay pose exactly the same problem again (on the same machine: the same plan). Nothing
else a solve reads is kept between solves — counters such as the fallback tally are statistics, not inputs.

``as_dict()`` / ``from_dict()`` give a JSON-ready form at full precision (Python's float repr round-trips), which
``nnmpc_node`` publishes in ``~/status`` with every solve.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


OPTIONAL_FIELDS = frozenset({"disturbance_damping"})
"""Fields a recording may lack (added later; missing = None): older recordings still load."""


@dataclass
class AdaptationState:
    """The weight-adaptation law's filters and log-gains (``adaptation.WeightAdaptation``); None before its first
    update."""

    log_gain: FloatArray | None = None
    pred_error: FloatArray | None = None
    steady_error: FloatArray | None = None


@dataclass
class ControllerMemory:
    """The NNMPC's state between solves (n joints, N the horizon). Arrays are float64 copies."""

    integral: FloatArray
    """(n,) the running integral of the position error I_past [rad·s] (the paper's P term)."""
    disturbance: FloatArray
    """(n,) the input-disturbance estimate d̂ [N·m] (mpc/disturbance.py)."""
    disturbance_gain: FloatArray
    """(n,) the input gain estimate ĝ (the model input is ĝ⊙u + d̂; ones when not estimated)."""
    disturbance_cov: FloatArray
    """(2n, 2n) the covariance P of [d̂, ĝ]; (3n, 3n) of [d̂, ĝ, β̂] when the damping is estimated."""
    disturbance_updates: int
    """How many filter updates d̂ has had (0: still the prior)."""
    torque_offset: FloatArray
    """(n,) τ_d of the optional torque-offset integrator [N·m] (added to the command)."""
    bias: FloatArray
    """(2n,) the optional model-error correction added to each predicted step."""
    last_u: FloatArray
    """(n,) the plan part of the last command (u_(−1) of the Δu term; what the hold fallback repeats) [N·m]."""
    sent: FloatArray
    """(m, n), m ≤ delay_steps + 2: the commands returned by the last m solves as the arm gets them (offset
    included, clipped), oldest first — the committed commands the plan starts behind and the commands that acted
    over the last periods (the estimator's input)."""
    plan: FloatArray | None = None
    """(N, n) the last plan (the next warm start, shifted)."""
    plan_age: int = 0
    """Periods since the plan was last solved (a fallback shifts it)."""
    last_state: FloatArray | None = None
    """(2n,) the measured state [q, q̇] of the last solve (the estimator's x_k)."""
    last_prediction: FloatArray | None = None
    """(2n,) what the last solve predicted for now (the model correction and the adaptation law use it)."""
    last_now: float | None = None
    """The clock of the last solve [s] (Δt of the integrators)."""
    last_reference: FloatArray | None = None
    """(n,) the last reference (a new one resets the integral)."""
    adaptation: AdaptationState = field(default_factory=AdaptationState)
    disturbance_damping: FloatArray | None = None
    """(n,) the damping estimate β̂ [N·m·s/rad] (the model input is ĝ⊙u + d̂ − β̂⊙q̇); None: not estimated (0)."""

    @classmethod
    def initial(cls, n_joints: int, disturbance_cov: FloatArray) -> ControllerMemory:
        """The memory of a controller that has not solved yet."""
        n = n_joints
        return cls(integral=np.zeros(n), disturbance=np.zeros(n), disturbance_gain=np.ones(n),
                   disturbance_cov=np.array(disturbance_cov),
                   disturbance_updates=0, torque_offset=np.zeros(n), bias=np.zeros(2 * n), last_u=np.zeros(n),
                   sent=np.zeros((0, n)))

    def copy(self) -> ControllerMemory:
        return copy.deepcopy(self)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready (nested lists of floats, None kept), full precision."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, AdaptationState):
                out[f.name] = {k.name: _plain(getattr(value, k.name)) for k in fields(value)}
            else:
                out[f.name] = _plain(value)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ControllerMemory:
        """The inverse of ``as_dict`` (a ValueError names a missing or malformed field)."""
        names = {f.name for f in fields(cls)}
        missing = names - set(data) - OPTIONAL_FIELDS
        if missing:
            raise ValueError(f"controller memory: missing {sorted(missing)}")
        kwargs: dict[str, Any] = {}
        for name in names:
            value: Any = data.get(name) if name in OPTIONAL_FIELDS else data[name]
            if name == "adaptation":
                value = value or {}
                kwargs[name] = AdaptationState(**{k: _array(value.get(k)) for k in
                                                  ("log_gain", "pred_error", "steady_error")})
            elif name in ("disturbance_updates", "plan_age"):
                kwargs[name] = int(value)
            elif name == "last_now":
                kwargs[name] = None if value is None else float(value)
            else:
                kwargs[name] = _array(value)
                if kwargs[name] is None and name not in ("plan", "last_state", "last_prediction", "last_reference",
                                                         *OPTIONAL_FIELDS):
                    raise ValueError(f"controller memory: {name} must not be null")
        return cls(**kwargs)


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _array(value: Any) -> FloatArray | None:
    if value is None:
        return None
    arr = np.array(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError("controller memory: NaN or inf in a recorded array")
    return arr
