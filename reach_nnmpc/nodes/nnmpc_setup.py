"""nnmpc_node's parameter table and the records it publishes, apart from the node's wiring: the parameters ↔
``MPCConfig`` mapping (``parameter_defaults``, ``build_config``), the PID baseline it can run instead, and the JSON
of ``~/config`` (``effective_config``) and of each solve in ``~/status`` (``solve_record``)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from reach_nnmpc.interfaces import NNMPC_NODE_PARAMETERS, EmptyList
from reach_nnmpc.model.fast import FastMLP
from reach_nnmpc.mpc.adaptation import WeightAdaptation
from reach_nnmpc.mpc.config import DISTURBANCE_FIELDS, SHAPING_FIELDS, MPCConfig, MPCConfigError
from reach_nnmpc.mpc.memory import ControllerMemory
from reach_nnmpc.mpc.pid import JointPID, load_pid_config
from reach_nnmpc.mpc.solve_result import MPCResult
from reach_nnmpc.nodes.params import ParameterError

PER_JOINT = ("q1", "q2", "r", "p", "u_min", "u_max", "torque_integral_gain", "torque_integral_limit",
             *DISTURBANCE_FIELDS, *SHAPING_FIELDS)
SCALARS = ("horizon", "dt", "solver", "max_evals", "max_solve_ms", "rhobeg", "xtol", "cobyla_scaling",
           "model_correction", "delay_steps", "delay_fraction", "torque_integral_deadband", "torque_integral_speed",
           "disturbance_estimate", "integral_limit", "disturbance_integral_speed", "disturbance_gain_max",
           "sqp_maxiter", "sqp_restart_iters",
           "reference_shaping")
"""MPCConfig fields that are node parameters as they are; the per-joint lists and ``blocks`` default to empty
(= MPCConfig's value, which depends on the number of joints)."""


def parameter_defaults(config: MPCConfig | None = None) -> dict[str, Any]:
    """nnmpc_node's parameter table: the controller's from ``config`` (MPCConfig's defaults), then the node's own."""
    config = config or MPCConfig()
    return {
        "joints": list(config.joints),
        **{key: getattr(config, key) for key in SCALARS},
        **{key: EmptyList(float) for key in PER_JOINT},
        "blocks": EmptyList(int),
        **NNMPC_NODE_PARAMETERS,
    }


def build_config(p: dict[str, Any]) -> MPCConfig:
    """MPCConfig from node parameters (empty per-joint lists keep the defaults)."""
    changes: dict[str, Any] = {"joints": tuple(p["joints"]), **{key: p[key] for key in SCALARS}}
    if p["blocks"]:
        changes["blocks"] = tuple(p["blocks"])
    defaults = MPCConfig()
    n = len(p["joints"])
    for key in PER_JOINT:
        if p[key]:
            changes[key] = tuple(p[key])
        elif n != defaults.n_joints:
            raise ParameterError(f"parameter {key!r} must be given for {n} joints (defaults are for 4)")
    if n != defaults.n_joints:
        from reach_nnmpc.arm import joint_by_name

        try:
            specs = [joint_by_name(j) for j in p["joints"]]
        except KeyError as exc:
            raise ParameterError(str(exc)) from None
        changes["q_min"] = tuple(s.position_min for s in specs)
        changes["q_max"] = tuple(s.position_max for s in specs)
    try:
        return MPCConfig(**changes)
    except (MPCConfigError, TypeError) as exc:
        raise ParameterError(f"bad MPC parameters: {exc}") from None


def pid_baseline(config: MPCConfig, mount: str) -> JointPID:
    """The PID baseline of reach_nnmpc/data/pid.yaml; its optional feed-forward is the static torque of the nominal,
    unloaded arm on ``mount`` (sim/statics.py): what an operator knows, never the payload."""
    pid = load_pid_config()
    gravity = None
    if pid.gravity_feedforward:
        from reach_nnmpc.sim import statics
        from reach_nnmpc.sim.params import ArmParams

        arm = ArmParams.nominal("inverted" if mount == "inverted" else "upright")

        def gravity(q: np.ndarray) -> np.ndarray:
            return statics.holding_torque(q, arm)

    return JointPID(pid.gains(config), gravity)


def solve_record(memory: ControllerMemory, res: MPCResult) -> dict[str, str]:
    """The status keys that make a solve reproducible, full precision (JSON; Python's float repr round-trips):
    ``memory`` the ``ControllerMemory`` the solve started from (``NNMPC.restore`` takes it back), ``plan`` the
    solve's plan (N × n), ``cost_exact`` its cost, ``command`` the command returned, ``disturbance`` the
    estimate the solve predicted with."""
    return {"memory": json.dumps(memory.as_dict()), "plan": json.dumps(res.plan.tolist()),
            "cost_exact": repr(float(res.cost)), "command": json.dumps([float(v) for v in res.u]),
            "disturbance": json.dumps([] if res.disturbance is None else res.disturbance.tolist())}


def effective_config(config: MPCConfig, controller: str, model_path: Path | str,
                     adaptation: WeightAdaptation | None) -> dict[str, Any]:
    """What ``~/config`` publishes: everything a replay needs to pose the same problems (replay/controller.py)."""
    path = Path(model_path)
    return {"controller": controller, "config": config.as_dict(), "model_path": str(model_path),
            "model_sha256": hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None,
            "adaptation": None if adaptation is None else dataclasses.asdict(adaptation.config)}


def no_model(joints: tuple[str, ...], dt: float) -> FastMLP:
    """Stands in for the model when the node runs the PID baseline: a zero network (Δ = 0), never used to control
    (the NNMPC object only keeps the counters the status reports)."""
    n = len(joints)
    return FastMLP([np.zeros((1, 3 * n)), np.zeros((2 * n, 1))], [np.zeros(1), np.zeros(2 * n)], np.zeros(3 * n),
                   np.ones(3 * n), np.ones(2 * n), np.zeros(2 * n), joints, dt)
