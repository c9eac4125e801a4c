"""The simulated underwater Reach Alpha 5: MuJoCo rigid-body physics behind the :class:`~reach_nnmpc.sim.plant.Plant`
protocol, in the arm's native units (rad, rad/s, mA; the jaws in mm, mm/s).

Model: :mod:`reach_nnmpc.sim.mjcf` (buoyancy at the COBs via gravcomp bodies, friction as joint damping and
frictionloss, added inertia in the armature). Per physics step (``params.timestep``, 2 ms) this module closes the
actuator loop in numpy and writes the joint torques into ``qfrc_applied``:

1. **Demand current** per joint, by mode (the protocol's MODE values):

   * CURRENT: the setpoint in mA, clamped to ±current limit like the arm clamps demands above its limit.
   * VELOCITY: the firmware's velocity PI (``velocity_kp``, ``velocity_ki`` in N·m per rad/s and per rad, converted
     to mA with the *nominal* Kt·Gr·η the firmware believes in), reference clamped to the velocity limit.
   * POSITION: position P (``position_kp``) → clamped velocity reference → the same PI.
   * POSITION_HOLD (0x1D) and STANDBY: POSITION on the angle held when the mode was entered.
   * ZERO_VELOCITY (0x15): the PI with a zero reference (drifts slowly under load; no position memory).
   * DISABLE, PASSIVE: zero demand. As in the protocol, control packets are ignored in these two modes.

   On entering a loop mode the PI integral starts at the torque that was being applied (bumpless transfer), so a
   switch from CURRENT to POSITION_HOLD does not drop the arm. These inner loops are approximations: the real
   firmware's gains are not published.
2. **Current that actually flows**: the motor bridge can only apply ±V, so with back-EMF e = Kv·Gr·q̇ the current
   is clamped to [(−V − e)/R, (V − e)/R] (DS Table 4 R, Kv; supply V in params). This derates the torque linearly
   to zero at the no-load speed ω_max = V/(Kv·Gr) (0.74 rad/s E/D/C, 0.81 rad/s B at 15 V) and brakes above it.
3. **Torque**: τ = Kt·Gr·η·(I − sat(I, ±I_deadband)) (docs/physics.md §2.3, RKD form), saturated at ±torque_limit;
   minus the quadratic water drag k_q·|q̇|·q̇ (§3.2). The payload's drag −½ρ·Cd·A·|v|·v is updated every encoder period
   (10 ms; it is ~1% of the friction torques, §3.2) and applied at its COM through ``xfrc_applied``.

Measurements, as the arm reports them: position = true angle + Gaussian noise, quantised to 0.1°; velocity =
difference of those encoder samples (taken every ``encoder_period``) over ``velocity_window`` (a moving-average
filter, resolution 0.1°/window); current = the current actually flowing (after the clamps, or the inner loop's),
plus noise. The jaws (device 0x01) are kinematic (:mod:`reach_nnmpc.sim.jaws`).

**Moving base** (``base_motion``, :mod:`reach_nnmpc.sim.base_motion`, docs/physics.md §6.2): before each physics
step ``opt.gravity`` is set to the apparent gravity in the vehicle frame at that step's start, so weight and
buoyancy turn and scale together. Without motion (None or a still one) gravity is never touched: the plant is then
exactly the fixed-base plant.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np

from reach_nnmpc.arm import CONTROLLED_JOINTS, joint_by_name
from reach_nnmpc.driver.protocol import Mode
from reach_nnmpc.sim.base_motion import BaseMotion
from reach_nnmpc.sim.jaws import KinematicJaws
from reach_nnmpc.sim.mjcf import LINK_BODIES, PAYLOAD_BODY, TCP_SITE, build_mjcf
from reach_nnmpc.sim.params import ArmParams, Mount
from reach_nnmpc.sim.payloads import Payload, load_payload
from reach_nnmpc.sim.plant import DeviceReading

CONTROLLED_DEVICE_IDS: tuple[int, ...] = (0x05, 0x04, 0x03, 0x02)
"""Device ids of E, D, C, B, in the order of :data:`reach_nnmpc.arm.CONTROLLED_JOINTS`."""
JAW_DEVICE_ID = 0x01
BROADCAST_ID = 0xFF

_HOLD_MODES = frozenset({Mode.POSITION_HOLD, Mode.STANDBY})
_LOOP_MODES = frozenset({Mode.VELOCITY, Mode.POSITION, Mode.POSITION_HOLD, Mode.STANDBY, Mode.ZERO_VELOCITY})
_OFF_MODES = frozenset({Mode.DISABLE, Mode.PASSIVE})


class MujocoArm:
    """The simulated arm. ``params`` defaults to :meth:`ArmParams.nominal`; ``payload`` is a :class:`Payload`, a
    built-in name (``"none"``, ``"wrench"``, ``"weights"``) or a YAML path; ``seed`` seeds the sensor noise;
    ``mount`` overrides ``params.mount``; ``base_motion`` moves the vehicle under the arm (None: a fixed base). Starts
    at rest at mid-range, every device in STANDBY (holding)."""

    controlled_device_ids: tuple[int, ...] = CONTROLLED_DEVICE_IDS
    joint_names: tuple[str, ...] = CONTROLLED_JOINTS

    def __init__(
        self,
        params: ArmParams | None = None,
        payload: Payload | str | Path | None = None,
        seed: int = 0,
        mount: Mount | None = None,
        base_motion: BaseMotion | None = None,
    ) -> None:
        params = params if params is not None else ArmParams.nominal()
        if mount is not None:
            params = params.with_mount(mount)
        if not isinstance(payload, Payload):
            payload = load_payload(payload)
        self.params = params
        self.payload: Payload | None = payload
        self.model = mujoco.MjModel.from_xml_string(build_mjcf(params, payload))
        self.data = mujoco.MjData(self.model)
        self._statics_data = mujoco.MjData(self.model)  # scratch state for holding_torque()
        self._rng = np.random.default_rng(seed)
        self._h = float(self.model.opt.timestep)
        self.base_motion = base_motion
        self._motion = None if base_motion is None or base_motion.is_still else base_motion

        p = params
        specs = [joint_by_name(name) for name in CONTROLLED_JOINTS]
        self._nominal_tpa = np.array([s.torque_per_amp for s in specs]) / 1000.0  # N·m/mA, the firmware's belief
        self._tpa = np.asarray(p.torque_per_amp, dtype=float) / 1000.0  # N·m/mA, the plant's truth
        self._ilim = np.asarray(p.current_limit_ma, dtype=float)
        self._tsat = np.asarray(p.torque_limit, dtype=float)
        self._deadband = np.asarray(p.current_deadband_ma, dtype=float)
        self._r_ohm = np.asarray(p.motor_resistance, dtype=float)
        self._emf_ma = np.asarray(p.back_emf_constant) * np.asarray(p.gear_ratio) / self._r_ohm * 1000.0  # mA/(rad/s)
        self._vmax_ma = p.supply_voltage / self._r_ohm * 1000.0  # mA the full supply drives through R
        self._kq = np.asarray(p.quadratic_drag, dtype=float)
        self._vlim = np.asarray(p.velocity_limit, dtype=float)
        self._qmin = np.asarray(p.position_min, dtype=float)
        self._qmax = np.asarray(p.position_max, dtype=float)
        self._kp_v = np.asarray(p.velocity_kp, dtype=float)
        self._ki_v = np.asarray(p.velocity_ki, dtype=float)
        self._kp_p = np.asarray(p.position_kp, dtype=float)
        self._int_lim = np.array([s.torque_limit for s in specs])  # anti-windup: the firmware's torque range

        self._qpos = self.data.qpos[:4]  # views into MuJoCo's state
        self._qvel = self.data.qvel[:4]
        self._qfrc = self.data.qfrc_applied[:4]

        self._payload_id = -1
        self._payload_drag = 0.0
        if payload is not None:
            self._payload_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, PAYLOAD_BODY)
            self._payload_drag = payload.drag_factor(p.water_density)
        self._vel6 = np.zeros(6)

        self._steps_per_encoder = max(1, round(p.encoder_period / self._h))
        self._window_samples = max(1, round(p.velocity_window / (self._steps_per_encoder * self._h)))
        self._window = self._window_samples * self._steps_per_encoder * self._h

        self._steps = 0
        self._pending = 0.0
        self._modes: dict[int, Mode] = {dev: Mode.STANDBY for dev in (*CONTROLLED_DEVICE_IDS, JAW_DEVICE_ID)}
        self._cmd_ma = np.zeros(4)
        self._vel_ref = np.zeros(4)
        self._pos_ref = np.zeros(4)
        self._integral = np.zeros(4)
        self._hold_ref = np.zeros(4)
        self._current = np.zeros(4)
        self._torque = np.zeros(4)
        self._enc = np.zeros((self._window_samples, 4))  # ring: the last window_samples encoder samples
        self._enc_head = 0
        self._vel_est = np.zeros(4)
        self._jaws = KinematicJaws(p)
        self._set_gravity()
        self.set_joint_positions(0.5 * (self._qmin + self._qmax))

    # --- Plant protocol -------------------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time [s] (whole physics steps taken)."""
        return self._steps * self._h

    def mode(self, device_id: int) -> Mode:
        return self._modes[self._check_device(device_id)]

    def set_mode(self, device_id: int, mode: Mode) -> None:
        for dev in self._devices(device_id):
            self._enter_mode(dev, Mode(mode))

    def set_setpoint(self, device_id: int, mode: Mode, value: float) -> None:
        """A CURRENT (mA), VELOCITY (rad/s; jaws mm/s) or POSITION (rad; jaws mm) setpoint. The packet switches the
        mode, except in DISABLE and PASSIVE, where control packets are ignored (protocol D1)."""
        mode = Mode(mode)
        if not math.isfinite(value):
            return  # the firmware cannot act on NaN; the driver never sends one
        for dev in self._devices(device_id):
            if self._modes[dev] in _OFF_MODES:
                continue
            if self._modes[dev] != mode:
                self._enter_mode(dev, mode)
            if dev == JAW_DEVICE_ID:
                self._jaws.setpoint(mode, value)
                continue
            i = CONTROLLED_DEVICE_IDS.index(dev)
            if mode == Mode.CURRENT:
                self._cmd_ma[i] = min(self._ilim[i], max(-self._ilim[i], value))
            elif mode == Mode.VELOCITY:
                self._vel_ref[i] = min(self._vlim[i], max(-self._vlim[i], value))
            elif mode == Mode.POSITION:
                self._pos_ref[i] = min(self._qmax[i], max(self._qmin[i], value))

    def advance(self, dt: float) -> None:
        """Integrate by ``dt`` seconds: as many whole physics steps as fit (the remainder carries over)."""
        if dt <= 0:
            return
        self._pending += dt
        n = int(self._pending / self._h + 1e-6)
        if n <= 0:
            return
        self._pending -= n * self._h
        self._jaws.advance(n * self._h)
        self._run(n)

    def read(self, device_id: int) -> DeviceReading:
        dev = self._check_device(device_id)
        p = self.params
        if dev == JAW_DEVICE_ID:
            return DeviceReading(round(self._jaws.position, 2), self._jaws.velocity, self._jaws.current_ma())
        i = CONTROLLED_DEVICE_IDS.index(dev)
        raw = float(self._qpos[i]) + p.encoder_noise * float(self._rng.standard_normal())
        position = round(raw / p.encoder_resolution) * p.encoder_resolution
        current = float(self._current[i]) + p.current_noise_ma * float(self._rng.standard_normal())
        return DeviceReading(position, float(self._vel_est[i]), current)

    # --- helpers for tests, data collection and other engineers ------------------------------------------------------
    def set_joint_positions(self, q4: Sequence[float] | np.ndarray, dq4: Sequence[float] | np.ndarray | float = 0.0,
                            ) -> None:
        """Put the arm at ``q4`` (E, D, C, B, rad) moving at ``dq4``; holds and position targets move there too, and
        the motors carry the static load (as if the arm had been holding there)."""
        q = np.asarray(q4, dtype=float).reshape(4)
        dq = np.broadcast_to(np.asarray(dq4, dtype=float), (4,))
        self.data.qpos[:4] = q
        self.data.qvel[:4] = dq
        self.data.qacc_warmstart[:] = 0.0
        self.data.xfrc_applied[:] = 0.0
        mujoco.mj_forward(self.model, self.data)
        res = self.params.encoder_resolution
        # encoder history consistent with the given velocity, so the first velocity reading is right
        ages = np.arange(self._window_samples - 1, -1, -1)[:, None] * self._steps_per_encoder * self._h
        self._enc[:] = np.round((q[None, :] - ages * dq[None, :]) / res) * res
        self._enc_head = self._window_samples - 1  # index of the newest sample
        self._vel_est = dq.copy()
        self._pos_ref = np.clip(q, self._qmin, self._qmax)
        self._hold_ref = self._pos_ref.copy()
        # "at rest" means held there: the current (and the inner loops' integral) already carry the static load,
        # through the plant's true map and dead-band, so a holding mode does not sag at the start
        load = self.holding_torque(q)
        needed = load / self._tpa + np.sign(load) * self._deadband
        self._current = np.clip(needed, -self._ilim, self._ilim)
        self._torque = np.clip(load, -self._tsat, self._tsat)
        self._integral = np.clip(self._current * self._nominal_tpa, -self._int_lim, self._int_lim)

    def joint_positions(self) -> np.ndarray:
        """True joint angles E, D, C, B [rad] (a copy)."""
        return self._qpos.copy()

    def joint_velocities(self) -> np.ndarray:
        """True joint velocities E, D, C, B [rad/s] (a copy)."""
        return self._qvel.copy()

    def joint_currents_ma(self) -> np.ndarray:
        """Current flowing in each motor in the last step [mA] (no measurement noise)."""
        return self._current.copy()

    def motor_torques(self) -> np.ndarray:
        """Output torque the motors applied in the last step [N·m] (after dead-band and saturation, before drag)."""
        return self._torque.copy()

    def tcp_position(self) -> np.ndarray:
        """World position of the TCP [m] (base frame; the inverted mount rotates the base)."""
        return self.data.site(TCP_SITE).xpos.copy()

    def holding_torque(self, q4: Sequence[float] | np.ndarray | None = None) -> np.ndarray:
        """Static torque (gravity − buoyancy) the joints must supply at rest at ``q4`` (default: the current pose),
        from MuJoCo: ``qfrc_bias − qfrc_gravcomp`` at q̇ = 0. Does not disturb the simulation state."""
        data = self._statics_data
        data.qpos[:4] = self._qpos if q4 is None else np.asarray(q4, dtype=float)
        mujoco.mj_forward(self.model, data)
        return (data.qfrc_bias[:4] - data.qfrc_gravcomp[:4]).copy()

    def link_body_ids(self) -> list[int]:
        return [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name) for name in LINK_BODIES]

    @property
    def timestep(self) -> float:
        return self._h

    # --- internals ----------------------------------------------------------------------------------------------------
    def _check_device(self, device_id: int) -> int:
        if device_id not in self._modes:
            raise KeyError(f"no device 0x{device_id:02X} on the Alpha 5 (ids 0x01..0x05)")
        return device_id

    def _devices(self, device_id: int) -> tuple[int, ...]:
        if device_id == BROADCAST_ID:
            return (*CONTROLLED_DEVICE_IDS, JAW_DEVICE_ID)
        return (self._check_device(device_id),)

    def _enter_mode(self, dev: int, mode: Mode) -> None:
        previous = self._modes[dev]
        self._modes[dev] = mode
        if dev == JAW_DEVICE_ID:
            self._jaws.enter_mode(mode)
            return
        i = CONTROLLED_DEVICE_IDS.index(dev)
        if mode == previous:
            return
        q = float(self._qpos[i])
        if mode in _HOLD_MODES:
            self._hold_ref[i] = min(self._qmax[i], max(self._qmin[i], q))
        elif mode == Mode.POSITION:
            self._pos_ref[i] = min(self._qmax[i], max(self._qmin[i], q))
        elif mode == Mode.VELOCITY:
            self._vel_ref[i] = 0.0
        elif mode == Mode.CURRENT:
            self._cmd_ma[i] = 0.0
        if mode in _LOOP_MODES and previous not in _LOOP_MODES:
            # bumpless: start the integral at the torque the firmware believes it was applying
            held = self._current[i] * self._nominal_tpa[i]
            self._integral[i] = min(self._int_lim[i], max(-self._int_lim[i], held))
        elif mode not in _LOOP_MODES:
            self._integral[i] = 0.0

    def _run(self, n: int) -> None:
        """``n`` physics steps with the actuator model closed around each.

        Scalar Python per joint on purpose: for four joints, numpy's per-call overhead (np.clip ≈ 5 µs) costs more
        than the arithmetic; this loop keeps the whole actuator model at a few µs per step."""
        model, data, h = self.model, self.data, self._h
        modes = [self._modes[dev] for dev in CONTROLLED_DEVICE_IDS]
        loop = [m in _LOOP_MODES for m in modes]
        any_loop = any(loop)
        use_pos = [m == Mode.POSITION or m in _HOLD_MODES for m in modes]
        pos_ref = [float(self._hold_ref[i] if modes[i] in _HOLD_MODES else self._pos_ref[i]) for i in range(4)]
        vel_ref = [float(self._vel_ref[i]) if modes[i] == Mode.VELOCITY else 0.0 for i in range(4)]
        demand = [float(self._cmd_ma[i]) if modes[i] == Mode.CURRENT else 0.0 for i in range(4)]
        ilim, tpa, tsat, db, kq = (v.tolist() for v in (self._ilim, self._tpa, self._tsat, self._deadband, self._kq))
        emf, vmax = self._emf_ma.tolist(), self._vmax_ma.tolist()
        kp_v, ki_v, kp_p, vlim, nominal_tpa, int_lim = (v.tolist() for v in (
            self._kp_v, self._ki_v, self._kp_p, self._vlim, self._nominal_tpa, self._int_lim))
        integral = self._integral.tolist()
        current = self._current.tolist()
        torque = self._torque.tolist()
        applied = [0.0, 0.0, 0.0, 0.0]
        qpos, qvel, qfrc = self._qpos, self._qvel, self._qfrc
        per_encoder = self._steps_per_encoder
        joints = range(4)
        motion, gravity, g = self._motion, model.opt.gravity, self.params.gravity
        for _ in range(n):
            w_all = qvel.tolist()
            q_all = qpos.tolist() if any_loop else w_all
            for i in joints:
                w = w_all[i]
                if loop[i]:
                    if use_pos[i]:
                        w_ref = kp_p[i] * (pos_ref[i] - q_all[i])
                        w_ref = min(vlim[i], max(-vlim[i], w_ref))
                    else:
                        w_ref = vel_ref[i]
                    err = w_ref - w
                    acc = min(int_lim[i], max(-int_lim[i], integral[i] + ki_v[i] * err * h))
                    integral[i] = acc
                    d = min(ilim[i], max(-ilim[i], (kp_v[i] * err + acc) / nominal_tpa[i]))
                else:
                    d = demand[i]
                back = emf[i] * w
                c = min(vmax[i] - back, max(-vmax[i] - back, d))  # the bridge's ±V against the back-EMF
                current[i] = c
                band = db[i]
                effective = c - band if c > band else (c + band if c < -band else 0.0)
                t = min(tsat[i], max(-tsat[i], tpa[i] * effective))
                torque[i] = t
                applied[i] = t - kq[i] * abs(w) * w
            qfrc[:] = applied
            if motion is not None:  # the vehicle's attitude and heave at this step's start
                gravity[:] = motion.gravity_tuple(self._steps * h, g)
            mujoco.mj_step(model, data)
            self._steps += 1
            if self._steps % per_encoder == 0:
                self._sample_encoders()
        self._integral = np.array(integral)
        self._current = np.array(current)
        self._torque = np.array(torque)
        self._set_gravity()

    def _set_gravity(self) -> None:
        """``opt.gravity`` = the apparent gravity at the present time (moving base only; see the module doc)."""
        if self._motion is not None:
            self.model.opt.gravity[:] = self._motion.gravity_tuple(self.time, self.params.gravity)

    def _sample_encoders(self) -> None:
        p = self.params
        res = p.encoder_resolution
        raw = self._qpos + p.encoder_noise * self._rng.standard_normal(4)
        sample = np.rint(raw / res) * res
        oldest = (self._enc_head + 1) % self._window_samples  # taken window_samples periods ago
        self._vel_est = (sample - self._enc[oldest]) / self._window
        self._enc[oldest] = sample
        self._enc_head = oldest
        if self._payload_id >= 0:
            mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, self._payload_id, self._vel6, 0)
            v = self._vel6[3:]
            self.data.xfrc_applied[self._payload_id, :3] = -self._payload_drag * float(np.linalg.norm(v)) * v
