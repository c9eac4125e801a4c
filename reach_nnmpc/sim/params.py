"""Physical parameters of the simulated underwater Reach Alpha 5.

Every number cites the section of ``docs/physics.md`` that gives it and its public source ("§x.y" below always means
docs/physics.md; source tags such as DS, FKD, RKD are listed there). Per-joint tuples are ordered E, D, C, B (device
ids 0x05, 0x04, 0x03, 0x02; the seed paper's joints 1-4). Units are SI (m, kg, kg·m², N·m, rad); the actuator map
is in N·m/A and mA as on the arm.

Link frames (docs/physics.md §2.1): link k (k = 1..4 = E, D, C, B) is expressed in the frame that follows the
``Rz(θ + offset)`` of standard-DH row k-1, with its origin on that joint's axis. The datasheet's inertia products
are SolidWorks-signed (+∫xy dm); :meth:`ArmParams.inertia_tensor` returns the physical tensor (off-diagonals =
−datasheet, §2.1).

The values the driver also uses (torque per amp Kt·Gr·η, current limits, position and velocity limits) are read
from :mod:`reach_nnmpc.arm`, so that the nominal plant and the driver agree exactly (§2.3: the driver's
map includes η, 20.2 / 7.10 N·m/A). The randomised plant then draws the true map within the 11–23.5 N·m/A band of
the maps in circulation, which the driver does not know.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from reach_nnmpc.arm import ALPHA5_JOINTS, CONTROLLED_JOINTS, joint_by_name

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]
Inertia6 = tuple[float, float, float, float, float, float]  # xx, yy, zz, xy, xz, yz (datasheet SolidWorks sign)
Mount = Literal["upright", "inverted"]

_MM = 1e-3
_KGMM2 = 1e-6  # kg·mm² -> kg·m²
_L = 1e-3  # litre -> m³

_SPECS = tuple(joint_by_name(name) for name in CONTROLLED_JOINTS)
_JAWS = joint_by_name("axis_a", ALPHA5_JOINTS)


def _per_joint(attr: str) -> Vec4:
    values = tuple(float(getattr(spec, attr)) for spec in _SPECS)
    return (values[0], values[1], values[2], values[3])


# Kinematics (the DH table and the TCP) live in reach_nnmpc/kinematics.py, shared with the description and the
# controller's task-space goals; this module holds the physical parameters only.

VISCOUS_FRICTION_RANGE: tuple[tuple[float, float], ...] = ((1.2, 5.3), (1.1, 4.9), (0.4, 1.8), (0.065, 0.54))
"""[N·m·s/rad] E, D, C, B: the randomised plant's viscous friction, drawn log-uniformly. The one public
identification on a real arm read in its own torque units gives 2.4 / 2.2 / 0.8 / 0.36 (the nominal) and read in
this project's N·m/A map 4.4 / 4.1 / 1.5 / 0.13 (docs/physics.md §2.4). The range runs from half the smaller
reading to the larger of 1.5 × the first and 1.2 × the second (the fit's error is up to 21 %)."""


@dataclass(frozen=True, slots=True)
class ArmParams:
    """All physical numbers of the simulated arm. Construct with :meth:`nominal` or :meth:`randomised`."""

    # --- links 1..4 (E, D, C, B): §2.1 (DS Table 2) and §5.1 ---------------------------------------------------------
    link_mass: Vec4 = (0.161, 0.380, 0.142, 0.355)  # kg, DS Table 2 (link 4 includes the closed jaws); ±5%
    link_com: tuple[Vec3, Vec3, Vec3, Vec3] = (  # m, DS Table 2 COM (frames above); ±3 mm
        (7.746 * _MM, 0.112 * _MM, 25.038 * _MM),
        (73.563 * _MM, -0.091 * _MM, -0.734 * _MM),
        (11.188 * _MM, -16.660 * _MM, 0.148 * _MM),
        (-0.030 * _MM, -1.482 * _MM, -100.881 * _MM),
    )
    link_inertia: tuple[Inertia6, Inertia6, Inertia6, Inertia6] = (  # kg·m² about the COM, DS Table 2; ±20%
        (109.469 * _KGMM2, 122.362 * _KGMM2, 43.987 * _KGMM2, 0.808 * _KGMM2, 29.828 * _KGMM2, 0.544 * _KGMM2),
        (82.697 * _KGMM2, 847.148 * _KGMM2, 868.483 * _KGMM2, -74.836 * _KGMM2, -1.866 * _KGMM2, 0.317 * _KGMM2),
        (63.596 * _KGMM2, 40.651 * _KGMM2, 75.158 * _KGMM2, -21.363 * _KGMM2, -0.802 * _KGMM2, 0.337 * _KGMM2),
        (615.921 * _KGMM2, 625.307 * _KGMM2, 62.574 * _KGMM2, 0.067 * _KGMM2, -7.916 * _KGMM2, -0.428 * _KGMM2),
    )
    link_volume: Vec4 = (0.032 * _L, 0.218 * _L, 0.032 * _L, 0.134 * _L)  # m³, DS Table 3 (§2.2); ±10%
    link_cob: tuple[Vec3, Vec3, Vec3, Vec3] = (  # m, DS Table 3 COB, same frames as the COMs
        (2 * _MM, -4 * _MM, 31 * _MM),
        (76 * _MM, 0.0, -1 * _MM),
        (2 * _MM, -4 * _MM, 29 * _MM),
        (0.0, 0.0, -97 * _MM),
    )
    # --- fixed base housing (DS link 0): no effect on the joints, kept for completeness and rendering ------------
    base_mass: float = 0.234  # kg, DS Table 2 link 0
    base_com: Vec3 = (-52.425 * _MM, -7.120 * _MM, -0.037 * _MM)  # m, DS Table 2 link 0
    base_inertia: Inertia6 = (
        45.012 * _KGMM2, 393.932 * _KGMM2, 397.995 * _KGMM2, 2.832 * _KGMM2, -4.115 * _KGMM2, -0.010 * _KGMM2,
    )  # kg·m², DS Table 2 link 0
    # --- environment --------------------------------------------------------------------------------------------
    water_density: float = 1000.0  # kg/m³, §2.2: 1000 (tank) or 1025 (sea)
    gravity: float = 9.81  # m/s², the value behind the §5.3 table
    mount: Mount = "upright"  # §6.1: unknown in the seed experiments; "inverted" (base roll π) flips g(q)
    # --- joint friction, drag and reflected inertia: §5.1 -----------------------------------------------------------
    armature: Vec4 = (0.15, 0.15, 0.15, 0.005)  # kg·m², Gr²·J_m, §2.5 (derived + FKD fit); ×/÷3
    added_inertia: Vec4 = (0.018, 0.015, 0.0024, 0.0)  # kg·m², §3.2 (Ca = 1); ±50%
    viscous_friction: Vec4 = (2.4, 2.2, 0.8, 0.36)  # N·m·s/rad, §2.4 (FKD real data); range: VISCOUS_RANGE
    coulomb_friction: Vec4 = (0.3, 0.3, 0.1, 0.1)  # N·m, §2.4 (FKD, RKD dead-band); 0–3× (B 0–2×)
    quadratic_drag: Vec4 = (0.08, 0.07, 0.006, 0.0)  # N·m·s², §3.2 (strip theory); ×/÷2
    # --- actuators: §2.3 and arm.py ----------------------------------------------------------------------
    torque_limit: Vec4 = (9.0, 9.0, 9.0, 2.8)  # N·m output saturation, §2.3 (URDF effort 9; B: 400 mA at 7.1)
    torque_per_amp: Vec4 = field(default_factory=lambda: _per_joint("torque_per_amp"))  # N·m/A, Kt·Gr·η DS Table 4
    current_limit_ma: Vec4 = field(default_factory=lambda: _per_joint("current_limit_ma"))  # mA, arm.py clamps
    # Driver dead-band τ = k·(I − sat(I, ±I_s)), §2.3 [RKD]. RKD's 43 mA largely *is* the static friction that
    # the Coulomb row already models (§2.4), so the nominal plant keeps a small 10 mA (the UVMS B variant, §2.3)
    # and the randomised plant spans 0–43 mA (E/D/C) and 0–20 mA (B, UVMS).
    current_deadband_ma: Vec4 = (10.0, 10.0, 10.0, 10.0)
    motor_resistance: Vec4 = (3.22, 3.22, 3.22, 38.6)  # Ω, DS Table 4
    back_emf_constant: Vec4 = (0.0116, 0.0116, 0.0116, 0.0545)  # V/(rad/s) at the motor, Kv DS Table 4
    gear_ratio: Vec4 = field(default_factory=lambda: _per_joint("gear_ratio"))  # DS Table 4 via arm.py
    # Supply voltage: not published (§7); 15 V (BlueROV2 4S battery) gives ω_max = V/(Kv·Gr) = 0.74 rad/s for
    # E/D/C and 0.81 rad/s for B (§1.5); randomised within 15–24 V.
    supply_voltage: float = 15.0
    velocity_limit: Vec4 = field(default_factory=lambda: _per_joint("velocity_limit"))  # rad/s, velocity-mode clamp
    position_min: Vec4 = field(default_factory=lambda: _per_joint("position_min"))  # rad, §1.4 via arm.py
    position_max: Vec4 = field(default_factory=lambda: _per_joint("position_max"))  # rad, via arm.py
    # --- inner loops of the firmware (VELOCITY / POSITION / HOLD modes): not published; our approximation --------
    # Velocity PI in output torque units, converted to mA with the nominal Kt·Gr·η (what the firmware believes).
    # E/D/C: ~25 rad/s velocity bandwidth on D (J ≈ 0.19 kg·m², Fv 2.2) and a ~7 rad/s integral corner that
    # breaks Coulomb friction within ~0.1 s; B (J ≈ 0.005, Fv 0.36): ~130 rad/s, 10 rad/s corner. All stay below
    # K·dt/J ≈ 0.35 at the smallest randomised armature, far inside the explicit-update stability bound of 2.
    velocity_kp: Vec4 = (3.0, 3.0, 3.0, 0.3)  # N·m·s/rad
    velocity_ki: Vec4 = (20.0, 20.0, 20.0, 3.0)  # N·m/rad
    position_kp: Vec4 = (3.0, 3.0, 3.0, 3.0)  # 1/s: position error -> velocity reference (then clamped)
    # --- sensing ---------------------------------------------------------------------------------------------------
    encoder_resolution: float = math.radians(0.1)  # rad, the arm reports 0.1° steps (§4)
    encoder_noise: float = math.radians(0.02)  # rad 1σ before quantisation: not published, 1/5 count (assumed)
    encoder_period: float = 0.01  # s, firmware encoder sampling for the velocity estimate (assumed 100 Hz)
    velocity_window: float = 0.05  # s, velocity = Δ(encoder)/window: 0.035 rad/s resolution (assumed)
    current_noise_ma: float = 1.0  # mA 1σ on the reported current (assumed)
    # --- jaws (axis A, device 0x01): kinematic only, see mujoco_arm.py ---------------------------------------------
    jaw_min_mm: float = float(_JAWS.position_min)  # mm, URDF axis_a 0–15 mm (§1.3) via arm.py
    jaw_max_mm: float = float(_JAWS.position_max)
    jaw_velocity_limit: float = float(_JAWS.velocity_limit)  # mm/s, §1.5 (3 mm/s)
    jaw_current_limit_ma: float = float(_JAWS.current_limit_ma)
    # --- integration ------------------------------------------------------------------------------------------------
    timestep: float = 0.002  # s; 1 ms in OSU (§3.1); 2 ms is stable with implicit damping and 25 steps per 50 ms

    # ---------------------------------------------------------------------------------------------------------------
    @classmethod
    def nominal(cls, mount: Mount = "upright") -> ArmParams:
        """The recommended parameter set (docs/physics.md §5.1)."""
        return cls(mount=mount)

    @classmethod
    def randomised(cls, seed: int, scale: float = 1.0, mount: Mount = "upright") -> ArmParams:
        """A plant drawn within the uncertainty ranges of docs/physics.md §5.1, reproducibly from ``seed``.

        ``scale`` shrinks (<1) or widens (>1) every range about the nominal value: 0 gives :meth:`nominal`.
        Multiplicative ranges (×/÷k) are sampled log-uniformly. Kinematics, limits and COBs stay exact.
        """
        if not 0.0 <= scale <= 2.0:
            raise ValueError(f"scale must be within [0, 2] (beyond, masses and inertias can reach zero), got {scale}")
        rng = np.random.default_rng(seed)
        base = cls(mount=mount)

        def lin(nominal: float, low: float, high: float) -> float:
            sample = float(rng.uniform(low, high))
            return max(0.0, nominal + scale * (sample - nominal))

        def rel(nominal: float, frac: float) -> float:  # ±frac
            return lin(nominal, nominal * (1 - frac), nominal * (1 + frac))

        def logr(nominal: float, factor: float) -> float:  # ×/÷factor
            return nominal * factor ** (scale * float(rng.uniform(-1.0, 1.0)))

        def logb(nominal: float, low: float, high: float) -> float:  # log-uniform in [low, high]
            sample = math.exp(float(rng.uniform(math.log(low), math.log(high))))
            return nominal * (sample / nominal) ** scale

        def vec4(values: list[float]) -> Vec4:
            return (values[0], values[1], values[2], values[3])

        def jitter(c: Vec3) -> Vec3:  # ±3 mm per component, §5.1
            d = rng.uniform(-3.0, 3.0, 3) * _MM * scale
            return (c[0] + float(d[0]), c[1] + float(d[1]), c[2] + float(d[2]))

        def scaled(t: Inertia6) -> Inertia6:
            # ±20% (§5.1), one factor per link: scaling the tensor as a whole keeps it physically valid (a
            # per-axis draw can break the triangle inequality Ixx + Iyy >= Izz that MuJoCo enforces).
            f = rel(1.0, 0.20)
            return (t[0] * f, t[1] * f, t[2] * f, t[3] * f, t[4] * f, t[5] * f)

        mass = vec4([rel(m, 0.05) for m in base.link_mass])  # ±5% §5.1
        com = tuple(jitter(c) for c in base.link_com)
        inertia = tuple(scaled(t) for t in base.link_inertia)
        volume = vec4([rel(v, 0.10) for v in base.link_volume])  # ±10% §5.1
        armature = vec4([logr(a, 3.0) for a in base.armature])  # ×/÷3 §5.1
        added = vec4([rel(a, 0.5) for a in base.added_inertia])  # ±50% §5.1
        # log-uniform within VISCOUS_FRICTION_RANGE: both unit readings of the one identification (§2.4)
        fv = vec4([logb(f, lo, hi) for f, (lo, hi) in zip(base.viscous_friction, VISCOUS_FRICTION_RANGE, strict=True)])
        # §2.4 "0–0.9" (E up to 0.88 in the FKD prior): 0–3× nominal for E/D/C; B 0–2× (0–0.2 N·m: FKD's prior
        # for B is 0.06 and the controller's bound on B is about 0.55 N·m, so 3× would leave a wrist that barely
        # moves under control)
        fc = vec4([lin(f, 0.0, k * f) for f, k in zip(base.coulomb_friction, (3.0, 3.0, 3.0, 2.0), strict=True)])
        kq = vec4([logr(k, 2.0) for k in base.quadratic_drag])  # ×/÷2 (Cd 1.0–1.2 and geometry) §5.1
        # τ↔current: 11–23.5 N·m/A for E/D/C (§2.3); B: the same relative span below its nominal 7.10 up to the
        # η-free 9.22 N·m/A (§2.3). The driver keeps using the nominal map, as on the real arm.
        tpa_ranges = ((11.0, 23.5),) * 3 + ((7.10 * 11.0 / 20.2, 9.22),)
        tpa = vec4([lin(n, lo, hi) for n, (lo, hi) in zip(base.torque_per_amp, tpa_ranges, strict=True)])
        # Saturation (§2.3): between the URDF 9 N·m and OSU's 10 N·m for E/D/C; B between the 200 and 400 mA the
        # paper's lab clamped real wrists at (1.4–2.8 N·m at 7.1 N·m/A); 2.8 N·m is also the 15 V stall torque.
        tsat_ranges = ((9.0, 10.0),) * 3 + ((1.4, 2.8),)
        tsat = vec4([lin(n, lo, hi) for n, (lo, hi) in zip(base.torque_limit, tsat_ranges, strict=True)])
        db_ranges = ((0.0, 43.0),) * 3 + ((0.0, 20.0),)  # RKD 43 mA; UVMS 10/20 mA for B (§2.3)
        deadband = vec4([lin(n, lo, hi) for n, (lo, hi) in zip(base.current_deadband_ma, db_ranges, strict=True)])
        voltage = lin(base.supply_voltage, 15.0, 24.0)  # §1.5: 15–24 V
        density = lin(base.water_density, 997.0, 1025.0)  # OSU fresh 997 – sea 1025 (§2.2)
        return replace(
            base,
            link_mass=mass,
            link_com=(com[0], com[1], com[2], com[3]),
            link_inertia=(inertia[0], inertia[1], inertia[2], inertia[3]),
            link_volume=volume,
            armature=armature,
            added_inertia=added,
            viscous_friction=fv,
            coulomb_friction=fc,
            quadratic_drag=kq,
            torque_per_amp=tpa,
            torque_limit=tsat,
            current_deadband_ma=deadband,
            supply_voltage=voltage,
            water_density=density,
        )

    # --- derived quantities -----------------------------------------------------------------------------------------
    @staticmethod
    def inertia_tensor(datasheet: Inertia6) -> np.ndarray:
        """The 3×3 physical inertia tensor from a datasheet row: off-diagonals = −(SolidWorks product), §2.1."""
        xx, yy, zz, xy, xz, yz = datasheet
        return np.array([[xx, -xy, -xz], [-xy, yy, -yz], [-xz, -yz, zz]], dtype=float)

    @property
    def omega_max(self) -> np.ndarray:
        """No-load speed at the supply voltage, V/(Kv·Gr) [rad/s] (docs/physics.md §1.5)."""
        return self.supply_voltage / (np.asarray(self.back_emf_constant) * np.asarray(self.gear_ratio))

    @property
    def total_armature(self) -> np.ndarray:
        """Rotor armature plus the water's added inertia about each joint [kg·m²] (both on the joint diagonal)."""
        return np.asarray(self.armature) + np.asarray(self.added_inertia)

    def with_mount(self, mount: Mount) -> ArmParams:
        return replace(self, mount=mount)
