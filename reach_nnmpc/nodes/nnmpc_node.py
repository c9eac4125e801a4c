"""nnmpc_node: the NNMPC on ROS topics. Everything that computes lives in reach_nnmpc.mpc (no ROS).

Parameters (defaults: MPCConfig for the controller's, reach_nnmpc.interfaces.NNMPC_NODE_PARAMETERS for the node's
own; config/nnmpc.yaml repeats both)
  model_path      the model file ("" = the packaged default model of ``mount``)
  mount           upright | inverted: which packaged model, and the PID baseline's unloaded-gravity feed-forward
  joints, horizon, dt, solver (sqp | cobyla | slsqp), max_evals, max_solve_ms, rhobeg, xtol, cobyla_scaling,
  model_correction
  q1, q2, r, p    per-joint weight lists;  u_min, u_max  per-joint torque bounds [N·m]
  blocks          move blocking (empty = MPCConfig's)
  torque_integral_gain, torque_integral_limit   per-joint lists (the torque-offset integrator, mpc/controller.py)
  torque_integral_deadband [rad], torque_integral_speed [rad/s]
  disturbance_estimate   the offset-free input-disturbance estimate (mpc/disturbance.py), with its per-joint
                  disturbance_process_std, disturbance_noise_q, disturbance_noise_dq, disturbance_noise_per_speed,
                  disturbance_noise_per_torque, disturbance_initial_std, disturbance_limit, disturbance_integral_gain,
                  disturbance_gain_process_std, disturbance_gain_initial_std; disturbance_integral_speed [rad/s];
                  disturbance_gain_max (the input gain ĝ's upper clamp); disturbance_damping_process_std,
                  disturbance_damping_initial_std, disturbance_damping_limit (the damping β the model lacks; a 0
                  limit: not estimated);
                  integral_limit [rad·s]
  reference_shaping   a new position reference (from ~/reference without velocities, a goal point or the
                  ``reference`` parameter) becomes a move from the measured position — accelerate, cruise, approach
                  exponentially (mpc/reference_shaping.py) — tracked over the horizon; per-joint shaping_speed
                  [rad/s], shaping_accel [rad/s²], shaping_rate [1/s]. A reference with velocities and a
                  ~/joint_trajectory are tracked as given.
  delay_steps     command delay compensated, in periods: 0 = the driver's ``command_sync: immediate`` (its default),
                  1 = ``command_sync: cycle``
  delay_fraction  with delay_steps 0: the lag of a command sent in the same cycle, in periods (0 ≤ α < 1)
  adaptation      the on-line weight law of mpc/adaptation.py
  controller      nnmpc | pid (pid: the baseline mpc/pid.py, gains reach_nnmpc/data/pid.yaml, same topics and
                  torque bounds, no model)
  state_timeout [s], reference (empty: hold the first measured position), diagnostics_period [s]
  base_frame      the frame of ~/goal_point and ~/markers (the arm's base_link);  markers_period [s] (0 = off)

Topics (names: reach_nnmpc.interfaces)
  sub  /joint_states               sensor_msgs/JointState (sensor QoS)
  sub  ~/reference                 sensor_msgs/JointState (by name)
  sub  ~/goal_point                geometry_msgs/PointStamped (base_frame)
  sub  ~/joint_trajectory          trajectory_msgs/JointTrajectory
  pub  effort_controller/commands  std_msgs/Float64MultiArray (reliable)
  pub  ~/status                    diagnostic_msgs/DiagnosticStatus (each solve: the memory it started from, its
                                   plan, cost and command at full precision, ``solve_record``)
  pub  ~/predicted                 trajectory_msgs/JointTrajectory
  pub  ~/config                    std_msgs/String, latched (transient local): JSON of the effective configuration
                                   (every MPCConfig field, the adaptation law's) and the model file's sha256
  pub  ~/markers                   visualization_msgs/MarkerArray
  pub  ~/active_reference          sensor_msgs/JointState
  pub  ~/solve_ms                  std_msgs/Float64
  pub  /diagnostics                diagnostic_msgs/DiagnosticArray

Empty weight / bound lists keep ``MPCConfig``'s tuned defaults.

Delay: with the driver's default ``command_sync: immediate`` the command goes out in the same cycle, as soon as the
solve is done, about half a period after the state it was computed from: ``delay_steps`` 0 with ``delay_fraction``
0.5 (the defaults) tells the controller so — it plans from the state that far into the current command's one-step
prediction (mpc/controller.py). With the driver's ``command_sync: cycle`` the command for the state of cycle k is
sent at the start of cycle k+1 and holds over [t_(k+1), t_(k+2)]: set ``delay_steps`` 1 and ``delay_fraction`` 0
(``reach-nnmpc demo --command-sync cycle`` sets all three); the controller then rolls the state through the command
already committed. A mismatch costs damping (the loop rings). ``~/predicted`` starts at the measured state: the first
``delay_steps`` points carry the committed commands, the rest the plan — except with ``delay_fraction``, where it
is the plan's rollout from the state that fraction of a period ahead (the point count stays horizon + 1).

Timing: one solve per new /joint_states message (a message with the same stamp as the previous one is not new).
Stale state: a state older than ``state_timeout`` (by its stamp against this node's clock; the driver stamps a state
with the time of the request it answers, so a late reply is an old state), or a state that
arrives after a gap longer than ``state_timeout``, is not commanded on: the node publishes nothing (not zero torque,
which would drop the arm), so the driver's command watchdog (``command_timeout``) takes its safe action (position
hold). When fresh states resume, the controller is reset (integral and warm start are stale) before solving.
A malformed parameter or a missing / bad model file is a clear error and exit code 2.

Task space (reach_nnmpc/nodes/task_space.py): a ``~/goal_point`` is turned by inverse kinematics into the joint
reference nearest the current pose (an unreachable point, or one in another frame, is a warning and the reference
stays); a ``~/joint_trajectory`` (names by joint, ``time_from_start`` from the header stamp, or from arrival when it
is zero) replaces the reference by the trajectory; a new ``~/reference`` or goal point ends it. ``~/markers`` shows
the measured arm, the plan's tool path, the reference's and the target in ``base_frame`` (E, D, C, B only).
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from reach_nnmpc.interfaces import (
    CONFIG,
    DIAGNOSTICS,
    EFFORT_COMMANDS,
    JOINT_STATES,
    NNMPC_CONTROLLER_STATUS_NAME,
    NNMPC_NODE,
    NNMPC_SOLVER_STATUS_NAME,
    PREDICTED,
    REFERENCE,
    STATUS,
)
from reach_nnmpc.mpc.adaptation import WeightAdaptation
from reach_nnmpc.mpc.controller import NNMPC, MPCResult
from reach_nnmpc.mpc.memory import ControllerMemory
from reach_nnmpc.mpc.pid import JointPID
from reach_nnmpc.mpc.problem import StepModel
from reach_nnmpc.nodes.nnmpc_setup import (
    build_config,
    effective_config,
    no_model,
    parameter_defaults,
    pid_baseline,
    solve_record,
)
from reach_nnmpc.nodes.params import ParameterError, declare_and_get
from reach_nnmpc.nodes.runner import run_node
from reach_nnmpc.nodes.task_space import TaskSpace


class NNMPCNode(Node):
    def __init__(self, **node_kwargs: Any) -> None:
        """``node_kwargs`` go to ``rclpy.node.Node`` (tests pass ``context`` and ``parameter_overrides``)."""
        super().__init__(NNMPC_NODE, **node_kwargs)
        p = declare_and_get(self, parameter_defaults())
        if not p["state_timeout"] > 0:
            raise ParameterError(f"parameter 'state_timeout' must be > 0, got {p['state_timeout']}")
        if not p["diagnostics_period"] > 0:
            raise ParameterError(f"parameter 'diagnostics_period' must be > 0, got {p['diagnostics_period']}")
        self.config = build_config(p)
        self.joints: tuple[str, ...] = self.config.joints
        n = len(self.joints)
        if p["reference"] and len(p["reference"]) != n:
            raise ParameterError(f"parameter 'reference' has {len(p['reference'])} values for {n} joints")
        self.reference: np.ndarray | None = np.asarray(p["reference"], dtype=float) if p["reference"] else None
        self.reference_velocity: np.ndarray | None = None
        if p["controller"] not in ("nnmpc", "pid"):
            raise ParameterError(f"parameter 'controller' must be 'nnmpc' or 'pid', got {p['controller']!r}")
        self.kind: str = p["controller"]
        if p["mount"] not in ("upright", "inverted"):
            raise ParameterError(f"parameter 'mount' must be 'upright' or 'inverted', got {p['mount']!r}")
        self.pid: JointPID | None = None
        self._pid_last_now: float | None = None
        if self.kind == "pid":  # the baseline: same topics, same bounds, no model; gains: reach_nnmpc/data/pid.yaml
            self.pid = pid_baseline(self.config, p["mount"])
            model_path: Path | str = "(none: PID baseline)"
            model: StepModel = no_model(self.joints, self.config.dt)
        else:
            from reach_nnmpc.model.modelfile import ModelFileError, load_model, packaged_model_path

            try:
                model_path = Path(p["model_path"]) if p["model_path"] else packaged_model_path(p["mount"])
                model = load_model(model_path, expect_joints=self.joints, expect_dt=self.config.dt).fast
            except ModelFileError as exc:
                raise ParameterError(f"model_path: {exc}") from None
        self.controller = NNMPC(model, self.config, WeightAdaptation() if p["adaptation"] else None)
        self.shaper = self.config.step_shaper()
        self.state_timeout = float(p["state_timeout"])
        self._last_stamp: tuple[int, int] | None = None
        self._last_rx: float | None = None
        self._stale_skipped = 0
        self._last_stale_age: float | None = None
        self._rejected = 0
        self._window: list[MPCResult] = []
        self.last_result: MPCResult | None = None

        self.cmd_pub = self.create_publisher(Float64MultiArray, EFFORT_COMMANDS,
                                             QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.status_pub = self.create_publisher(DiagnosticStatus, STATUS, 10)
        self.pred_pub = self.create_publisher(JointTrajectory, PREDICTED, 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS, 10)
        # latched: a logger that starts later still records what this run was configured with
        self.config_pub = self.create_publisher(String, CONFIG, QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.config_pub.publish(String(data=json.dumps(effective_config(
            self.config, self.kind, model_path, self.controller.adaptation))))
        self.create_subscription(JointState, JOINT_STATES, self._on_state, qos_profile_sensor_data)
        self.create_subscription(JointState, REFERENCE, self._on_reference, 10)
        self.create_timer(float(p["diagnostics_period"]), self._publish_diagnostics)
        self.task = TaskSpace(self, self.joints, self.config, self._set_reference, p["base_frame"],
                              p["markers_period"])
        self.get_logger().info(f"model {model_path}, solver {self.config.solver}, joints {list(self.joints)}, "
                               f"N={self.config.horizon}, dt={self.config.dt}")

    # --- inputs --------------------------------------------------------------------------------------------------
    def _pick(self, msg: JointState, values: Sequence[float]) -> np.ndarray | None:
        index = {name: i for i, name in enumerate(msg.name)}
        if any(j not in index for j in self.joints) or len(values) != len(msg.name):
            return None
        return np.asarray([values[index[j]] for j in self.joints], dtype=float)

    def _on_reference(self, msg: JointState) -> None:
        position = self._pick(msg, msg.position)
        if position is None or not np.all(np.isfinite(position)):
            self.get_logger().warning(f"reference rejected: needs finite positions for {list(self.joints)}")
            return
        velocity = self._pick(msg, msg.velocity) if len(msg.velocity) else None
        self.task.trajectory = None
        self.reference = position
        self.reference_velocity = velocity if velocity is not None and np.all(np.isfinite(velocity)) else None

    def _set_reference(self, position: np.ndarray, velocity: np.ndarray | None) -> None:
        self.reference, self.reference_velocity = position, velocity

    def _on_state(self, msg: JointState) -> None:
        rx = time.monotonic()
        stamp = (int(msg.header.stamp.sec), int(msg.header.stamp.nanosec))
        if stamp == self._last_stamp and stamp != (0, 0):
            return  # not a new state
        self._last_stamp = stamp
        # the gap counts from the last state commanded on: old states arriving steadily are no reason to carry on
        gap = None if self._last_rx is None else rx - self._last_rx
        if stamp != (0, 0):
            age = self.get_clock().now().nanoseconds * 1e-9 - (stamp[0] + stamp[1] * 1e-9)
            if age > self.state_timeout:  # the driver stamps a state with the request it answers: this one is old
                self._stale_skipped += 1
                self._last_stale_age = age
                return
        self._last_rx = rx
        self._last_stale_age = None
        q = self._pick(msg, msg.position)
        dq = self._pick(msg, msg.velocity)
        if q is None or dq is None or not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
            self._rejected += 1
            return
        if gap is not None and gap > self.state_timeout:
            self.controller.reset()  # resuming after a stale period: integral and warm start are out of date
            if self.shaper is not None:
                self.shaper.reset()  # ... and so is the move: it restarts from where the arm is now
            if self.pid is not None:
                self.pid.reset()
                self._pid_last_now = None
        self.task.last_q = q
        if self.reference is None:
            self.reference = q.copy()  # no reference yet: hold where the arm is
        if self.task.trajectory is not None:
            self._set_reference(*self.task.trajectory.sample(self.task.clock_s()))
        memory = self.controller.snapshot() if self.pid is None else None
        try:
            result, inputs = self._solve(q, dq, rx)
        except ValueError as exc:
            self._rejected += 1
            self.get_logger().warning(f"state rejected: {exc}", throttle_duration_sec=1.0)
            return
        self.cmd_pub.publish(Float64MultiArray(
            layout=_layout(len(self.joints)), data=[float(x) for x in result.u]))
        self.last_result = result
        self._window.append(result)
        self._publish_status(result, rx, memory, inputs)
        if self.pid is None:
            self._publish_predicted(result, msg)
        self.task.publish(q, self.reference, self.reference_velocity, result, msg.header.stamp,
                          planned=self.pid is None)

    def _solve(self, q: np.ndarray, dq: np.ndarray, now: float) -> tuple[MPCResult, dict[str, Any] | None]:
        """The command, and the inputs the NNMPC's solve was a function of besides its memory (None for the PID):
        recorded in ~/status (replay/controller.py)."""
        assert self.reference is not None
        if self.pid is None:
            r_q: np.ndarray = self.reference
            r_dq, changed = self.reference_velocity, None
            if self.task.trajectory is not None:  # the trajectory over the horizon: tracked, not chased
                r_q, r_dq, changed = self.task.reference_rows()
                if self.shaper is not None:
                    self.shaper.reset()  # the reference after the trajectory is a new move
            elif self.shaper is not None and r_dq is None:  # a position step: shaped into a move
                r_q, r_dq, changed = self.shaper.reference_rows(now, q, self.reference)
            inputs = {"q": q.tolist(), "dq": dq.tolist(), "r_q": np.asarray(r_q).tolist(),
                      "r_dq": None if r_dq is None else np.asarray(r_dq).tolist(), "reference_changed": changed}
            return self.controller.solve(q, dq, r_q, r_dq, now=now, reference_changed=changed), inputs
        start = time.perf_counter()
        last = self._pid_last_now
        dt = self.config.dt if last is None else float(np.clip(now - last, 1e-3, 2 * self.config.dt))
        self._pid_last_now = now
        u = self.pid.step(q, dq, self.reference, dt)
        x = np.concatenate([q, dq])[None, :]
        return MPCResult(u=u, plan=u[None, :], predicted=x, cost=float("nan"), nfev=0,
                         solve_ms=(time.perf_counter() - start) * 1000.0, max_violation=0.0, status="pid"), None

    # --- outputs -------------------------------------------------------------------------------------------------
    def _publish_status(self, res: MPCResult, now: float, memory: ControllerMemory | None = None,
                        inputs: dict[str, Any] | None = None) -> None:
        """``now``: the clock the solve was given; ``memory``: the controller's memory the solve started from;
        ``inputs``: the state and reference it was given (full precision)."""
        level = DiagnosticStatus.OK if res.fallback is None else DiagnosticStatus.WARN
        values = {
            "solve_ms": f"{res.solve_ms:.3f}", "nfev": str(res.nfev), "cost": f"{res.cost:.6g}",
            "max_violation": f"{res.max_violation:.3g}", "fallbacks": str(self.controller.fallback_count),
            "solver": self.config.solver if self.pid is None else "pid", "status": res.status,
            "fallback": res.fallback or "",
            # the configuration a replay needs to pose the same problem (reach-nnmpc replay --controller), the
            # clock the solve was given (the integrators' Δt) and the solver's evaluation count (a solve cut by the
            # wall clock is re-run with that budget): with them the replay is exact
            "horizon": str(self.config.horizon), "delay_steps": str(self.config.delay_steps),
            "delay_fraction": repr(self.config.delay_fraction), "now": repr(now), "evals": str(res.solver_evals),
        }
        if self.pid is None:
            # the controller's memory after this solve, at full precision: a replay of a recording that starts
            # mid-run restores it instead of guessing (reach_nnmpc/replay/controller.py)
            after = {"integral": self.controller.integral, "torque_offset": self.controller.torque_offset,
                     "bias": self.controller.bias}
            for key, vector in after.items():
                values[key] = ",".join(repr(float(x)) for x in vector)
        if memory is not None:
            values.update(solve_record(memory, res))
        if inputs is not None:
            values["inputs"] = json.dumps(inputs)
        if self.controller.adaptation is not None and self.controller.adaptation.gain.size:
            values["adaptation_gain"] = ",".join(f"{g:.3f}" for g in self.controller.adaptation.gain)
        self.status_pub.publish(DiagnosticStatus(
            level=level, name=NNMPC_SOLVER_STATUS_NAME, hardware_id="nnmpc",
            message=res.status if res.fallback is None else f"fallback {res.fallback}: {res.fallback_reason}",
            values=[KeyValue(key=k, value=v) for k, v in values.items()]))

    def _publish_predicted(self, res: MPCResult, state: JointState) -> None:
        n = len(self.joints)
        traj = JointTrajectory(joint_names=list(self.joints))
        traj.header.stamp = state.header.stamp
        # from the measured state: the delay steps (committed commands), then the plan's rollout
        if res.delay_states is not None and res.committed is not None and len(res.committed):
            states = np.vstack([res.delay_states[:-1], res.predicted])
            efforts = np.vstack([res.committed, res.plan])
        else:
            states, efforts = res.predicted, res.plan
        for k, x in enumerate(states):
            t = k * self.config.dt
            sec = int(t)
            point = JointTrajectoryPoint(positions=[float(v) for v in x[:n]], velocities=[float(v) for v in x[n:]],
                                         time_from_start=Duration(sec=sec, nanosec=min(round((t - sec) * 1e9),
                                                                                        999_999_999)))
            if k < len(efforts):
                point.effort = [float(v) for v in efforts[k]]
            traj.points.append(point)
        self.pred_pub.publish(traj)

    def _publish_diagnostics(self) -> None:
        window, self._window = self._window, []
        stale = self._last_rx is None or time.monotonic() - self._last_rx > self.state_timeout
        values = {"solves": str(len(window)), "fallbacks_total": str(self.controller.fallback_count),
                  "stale_states_skipped": str(self._stale_skipped), "states_rejected": str(self._rejected),
                  "solver": self.config.solver, "commanding": str(not stale).lower()}
        if window:
            ms = np.array([r.solve_ms for r in window])
            values.update({"solve_ms_p50": f"{np.median(ms):.3f}", "solve_ms_max": f"{ms.max():.3f}",
                           "nfev_p50": f"{np.median([r.nfev for r in window]):.1f}",
                           "cost": f"{window[-1].cost:.6g}", "max_violation": f"{window[-1].max_violation:.3g}"})
        for reason, count in sorted(self.controller.fallbacks.items()):
            values[f"fallback[{reason}]"] = str(count)
        if stale and self._last_stale_age is not None:
            level, message = DiagnosticStatus.WARN, (
                f"joint states too old ({self._last_stale_age:.3f} s > state_timeout {self.state_timeout} s): "
                "not commanding")
        elif stale:
            level, message = DiagnosticStatus.WARN, "no fresh joint state: not commanding"
        elif any(r.fallback for r in window):
            level, message = DiagnosticStatus.WARN, "solver fallbacks in the last period"
        else:
            level, message = DiagnosticStatus.OK, "ok"
        status = DiagnosticStatus(level=level, name=NNMPC_CONTROLLER_STATUS_NAME, hardware_id="nnmpc",
                                  message=message, values=[KeyValue(key=k, value=v) for k, v in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(array)


def _layout(n: int) -> Any:
    from std_msgs.msg import MultiArrayLayout

    return MultiArrayLayout(dim=[MultiArrayDimension(label="joints", size=n, stride=n)], data_offset=0)


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(NNMPC_NODE, NNMPCNode, argv)


if __name__ == "__main__":
    sys.exit(main())
