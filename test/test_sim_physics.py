"""Physics checks of the simulated Reach Alpha 5 against hand computations and the reference's numbers.

Reference: docs/physics.md ("§x.y" below). The independent computation is reach_nnmpc/kinematics.py (numpy DH
forward kinematics) and reach_nnmpc/sim/statics.py (per-link COM/COB on it), not MuJoCo.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from reach_nnmpc import kinematics
from reach_nnmpc.arm import CONTROLLED_JOINTS, joint_by_name
from reach_nnmpc.driver.protocol import Mode
from reach_nnmpc.sim import statics
from reach_nnmpc.sim.mjcf import DH_END_SITE
from reach_nnmpc.sim.mujoco_arm import CONTROLLED_DEVICE_IDS, JAW_DEVICE_ID, MujocoArm
from reach_nnmpc.sim.params import VISCOUS_FRICTION_RANGE, ArmParams, Mount
from reach_nnmpc.sim.payloads import Payload, load_payload

R1 = (1.7, 1.8, 1.6, 1.6)  # §5.3 / seed paper references
R2 = (2.5, 2.0, 1.6, 2.2)
NOMINAL = ArmParams.nominal()
AIR = dataclasses.replace(NOMINAL, water_density=0.0)
# The §5.3 table's payload assumptions: wrench 0.5 kg steel (64 cm³) with its COM at the TCP or 0.10 m past it
# along the forearm; the 1 kg *steel* block with its COM 0.03 m past the TCP (the built-in "weights"); 2 kg, V = 0.
WRENCH_AT_TCP = Payload("wrench_tcp", 0.5, 6.4e-5)
WRENCH_PAST_TCP = Payload("wrench_past", 0.5, 6.4e-5, (0.0, 0.0, 0.10))
TWO_KG = Payload("two_kg", 2.0, 0.0)

# §5.3: case -> (params, payload, g(r1), g(r2), max |g_D|, max |g_C| over the D and C ranges)
TABLE_5_3: dict[str, tuple[ArmParams, Payload | None, tuple[float, ...], tuple[float, ...], float, float]] = {
    "no payload, air": (AIR, None, (0, 0.90, -0.01, 0), (0, 0.70, 0.07, 0), 1.39, 0.39),
    "no payload, water": (NOMINAL, None, (0, 0.54, -0.01, 0), (0, 0.42, 0.05, 0), 0.86, 0.25),
    "wrench, COM at TCP": (NOMINAL, WRENCH_AT_TCP, (0, 1.03, 0.06, 0), (0, 0.69, 0.27, 0), 2.27, 1.03),
    "wrench, COM 0.10 m past TCP": (NOMINAL, WRENCH_PAST_TCP, (0, 0.95, 0.15, 0), (0, 0.52, 0.43, 0), 2.70, 1.45),
    "1 kg steel block": (NOMINAL, "weights", (0, 1.48, 0.18, 0), (0, 0.86, 0.59, 0), 3.95, 2.06),  # type: ignore[dict-item]
    "2 kg at TCP (V = 0)": (NOMINAL, TWO_KG, (0, 2.82, 0.31, 0), (0, 1.67, 1.06, 0), 7.36, 3.81),
}


def _payload(value: Payload | str | None) -> Payload | None:
    return value if isinstance(value, Payload) or value is None else load_payload(value)


def _mujoco_holding(arm: MujocoArm, poses: np.ndarray) -> np.ndarray:
    """qfrc_bias − qfrc_gravcomp at rest for each pose (N×4): what the joints must apply."""
    data = mujoco.MjData(arm.model)
    out = np.empty((len(poses), 4))
    for k, q in enumerate(poses):
        data.qpos[:4] = q
        data.qvel[:] = 0.0
        mujoco.mj_forward(arm.model, data)
        out[k] = data.qfrc_bias[:4] - data.qfrc_gravcomp[:4]
    return out


def _agree(value: float, expected: float, rel: float = 0.05, printed: float = 0.01) -> bool:
    """Within 5%, or within one printed digit (0.01 N·m) for the table's near-zero entries."""
    return abs(value - expected) <= max(rel * abs(expected), printed + 1e-9)


# --- kinematics -----------------------------------------------------------------------------------------------------
def test_forward_kinematics_matches_dh() -> None:
    arm = MujocoArm()
    rng = np.random.default_rng(1)
    lo, hi = np.asarray(NOMINAL.position_min), np.asarray(NOMINAL.position_max)
    for q in [np.zeros(4), np.array(R1), np.array(R2), *rng.uniform(lo, hi, (20, 4))]:
        arm.set_joint_positions(q)
        expected = kinematics.forward_kinematics(q)
        site = arm.data.site(DH_END_SITE)
        np.testing.assert_allclose(site.xpos, expected[:3, 3], atol=1e-9)
        np.testing.assert_allclose(site.xmat.reshape(3, 3), expected[:3, :3], atol=1e-9)
        np.testing.assert_allclose(arm.tcp_position(), expected[:3, 3], atol=1e-9)


def test_outer_reach_from_shoulder() -> None:
    """§1.2: outer reach from the shoulder a1 + √(d3² + a2²) = 331.8 mm (independent of the DH code)."""
    frames, _ = kinematics.link_frames(R1)
    shoulder = frames[1][:3, 3]
    reach = max(
        float(np.linalg.norm(kinematics.forward_kinematics((1.7, 1.8, c, 1.6))[:3, 3] - shoulder))
        for c in np.linspace(-math.pi, math.pi, 3601)
    )
    assert reach == pytest.approx(0.3318, abs=2e-4)


def test_model_carries_the_datasheet_masses() -> None:
    """Each link body + its COB body weighs the DS Table 2 mass; the moving links total 1.038 kg (§2.2)."""
    arm = MujocoArm()
    masses = [arm.model.body_subtreemass[b] for b in arm.link_body_ids()]
    # subtree masses: link_e carries everything downstream
    assert masses[0] == pytest.approx(1.038, abs=1e-9)
    assert masses[3] == pytest.approx(0.355, abs=1e-9)


# --- statics ----------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("case", list(TABLE_5_3))
def test_static_holding_torque_matches_reference_table(case: str) -> None:
    params, payload_spec, g_r1, g_r2, max_d, max_c = TABLE_5_3[case]
    payload = _payload(payload_spec)
    arm = MujocoArm(params=params, payload=payload)
    mj = _mujoco_holding(arm, np.array([R1, R2]))
    for k, (q, expected) in enumerate(((R1, g_r1), (R2, g_r2))):
        hand = statics.holding_torque(q, params, payload)
        np.testing.assert_allclose(mj[k], hand, atol=1e-9)  # MuJoCo == the hand computation
        for j in range(4):
            assert _agree(mj[k, j], expected[j]), f"{case} at {q}: joint {j} {mj[k, j]:.3f} vs table {expected[j]}"
    # max |g| over the D and C ranges (§5.3 last column), on a fine grid with E, B at r1
    d_grid, c_grid = np.meshgrid(np.linspace(0.0, 3.49, 176), np.linspace(0.0, 3.22, 162))
    poses = np.column_stack([np.full(d_grid.size, 1.7), d_grid.ravel(), c_grid.ravel(), np.full(d_grid.size, 1.6)])
    tau = np.abs(_mujoco_holding(arm, poses))
    assert _agree(float(tau[:, 1].max()), max_d), f"{case}: max |g_D| {tau[:, 1].max():.3f} vs {max_d}"
    assert _agree(float(tau[:, 2].max()), max_c), f"{case}: max |g_C| {tau[:, 2].max():.3f} vs {max_c}"


@pytest.mark.parametrize("payload_name", ["none", "wrench", "weights"])
@pytest.mark.parametrize("mount", ["upright", "inverted"])
def test_mujoco_statics_equal_hand_statics_everywhere(payload_name: str, mount: Mount) -> None:
    params = ArmParams.randomised(7, mount=mount)  # not only the nominal numbers
    payload = load_payload(payload_name)
    arm = MujocoArm(params=params, payload=payload)
    poses = np.random.default_rng(3).uniform(params.position_min, params.position_max, (10, 4))
    mj = _mujoco_holding(arm, poses)
    for k, q in enumerate(poses):
        np.testing.assert_allclose(mj[k], statics.holding_torque(q, params, payload), atol=1e-9)


def test_inverted_mount_flips_the_restoring_torque() -> None:
    """§5.3: an inverted mount flips the signs; magnitudes are unchanged."""
    up = MujocoArm(payload="weights").holding_torque(R1)
    down = MujocoArm(payload="weights", mount="inverted").holding_torque(R1)
    np.testing.assert_allclose(down, -up, atol=1e-9)


def test_wrench_loads_the_wrist_and_block_loads_the_shoulder() -> None:
    """§5.3: B feels gravity only through an off-axis payload COM (the wrench, held across the jaws: 0.436 kg net at
    10 cm, 0.43 N·m, most of the controller's ±0.55 N·m on B and a third of the driver's 1.42 N·m clamp, a larger
    share than the wrench's load on D of D's clamp); the 1 kg block loads the shoulder D most."""
    grid = np.meshgrid(np.linspace(0.0, 3.49, 15), np.linspace(0.0, 3.22, 15), np.linspace(0.0, 3.22, 33))
    sweep = np.column_stack([np.full(grid[0].size, 1.7), *(axis.ravel() for axis in grid)])
    empty = np.abs(_mujoco_holding(MujocoArm(), sweep)).max(axis=0)
    wrench = np.abs(_mujoco_holding(MujocoArm(payload="wrench"), sweep)).max(axis=0)
    block = np.abs(_mujoco_holding(MujocoArm(payload="weights"), sweep)).max(axis=0)
    b_limit, d_limit = joint_by_name("axis_b").torque_limit, joint_by_name("axis_d").torque_limit
    assert empty[3] < 0.01
    assert wrench[3] == pytest.approx(0.436 * 9.81 * 0.10, rel=0.02)  # net weight x 10 cm, at its worst pose
    assert wrench[3] / b_limit > (wrench[1] - empty[1]) / d_limit  # the wrist is the payload-sensitive joint
    assert block[3] < 0.01  # gripped on the wrist axis
    assert block[1] - empty[1] > max(block[2] - empty[2], wrench[1] - empty[1])  # the block loads D most


# --- dynamics through the Plant API ----------------------------------------------------------------------------------
def _mechanical_energy(arm: MujocoArm) -> float:
    mass = np.zeros((arm.model.nv, arm.model.nv))
    mujoco.mj_fullM(arm.model, arm.data, mass)  # includes the armature (rotor + added inertia)
    dq = arm.data.qvel
    kinetic = 0.5 * float(dq @ mass @ dq)
    return kinetic + statics.potential_energy(arm.joint_positions(), arm.params, arm.payload)


def test_free_decay_loses_energy() -> None:
    arm = MujocoArm(payload="wrench")
    arm.set_joint_positions((3.0, 1.6, 1.2, 1.6), (0.6, 0.5, -0.6, 0.8))
    for dev in CONTROLLED_DEVICE_IDS:
        arm.set_mode(dev, Mode.DISABLE)
    energy = [_mechanical_energy(arm)]
    for _ in range(300):  # 3 s
        arm.advance(0.01)
        energy.append(_mechanical_energy(arm))
    steps = np.diff(energy)
    assert energy[-1] < energy[0] - 0.05
    assert steps.max() < 1e-4  # never gains energy (beyond integration round-off)


def test_joint_limits_hold_under_max_torque() -> None:
    arm = MujocoArm(payload="weights")
    limits_lo, limits_hi = np.asarray(NOMINAL.position_min), np.asarray(NOMINAL.position_max)
    seen_lo, seen_hi = np.full(4, np.inf), np.full(4, -np.inf)
    peak_speed = np.zeros(4)
    for sign in (+1.0, -1.0, +1.0):
        for dev, name in zip(CONTROLLED_DEVICE_IDS, CONTROLLED_JOINTS, strict=True):
            arm.set_setpoint(dev, Mode.CURRENT, sign * 10 * joint_by_name(name).current_limit_ma)  # clamped
        for _ in range(900):  # 9 s: E needs ~8.3 s end to end at ω_max
            arm.advance(0.01)
            q = arm.joint_positions()
            seen_lo, seen_hi = np.minimum(seen_lo, q), np.maximum(seen_hi, q)
            peak_speed = np.maximum(peak_speed, np.abs(arm.joint_velocities()))
    assert np.all(seen_lo >= limits_lo - 0.005), seen_lo
    assert np.all(seen_hi <= limits_hi + 0.005), seen_hi
    np.testing.assert_allclose(seen_lo, limits_lo, atol=0.02)  # every joint did reach both stops
    np.testing.assert_allclose(seen_hi, limits_hi, atol=0.02)
    # back-EMF: with full current nothing runs much faster than the no-load speed (gravity may add a little)
    assert np.all(peak_speed <= 1.15 * NOMINAL.omega_max), peak_speed
    currents = np.abs(arm.joint_currents_ma())
    assert np.all(currents <= np.asarray(NOMINAL.current_limit_ma) + 1e-9)


def test_shoulder_rises_above_holding_torque_and_sinks_when_released() -> None:
    """Current mode through the Plant API: D gets its holding torque + 1 N·m, then zero current."""
    arm = MujocoArm(payload="wrench")
    start = (3.0, 1.2, 1.6, 1.6)
    arm.set_joint_positions(start)
    for dev in (0x05, 0x03, 0x02):
        arm.set_mode(dev, Mode.POSITION_HOLD)
    spec = joint_by_name("axis_d")
    hold = float(arm.holding_torque(start)[1])
    assert hold > 0.3
    arm.set_setpoint(0x04, Mode.CURRENT, spec.torque_to_current_ma(hold + 1.0))
    tcp_start = arm.tcp_position()[2]
    arm.advance(1.0)
    risen = arm.read(0x04).position
    assert risen > start[1] + 0.1
    assert arm.tcp_position()[2] > tcp_start + 0.01
    assert arm.read(0x04).velocity > 0.05
    arm.set_setpoint(0x04, Mode.CURRENT, 0.0)
    arm.advance(1.5)
    assert arm.read(0x04).position < risen - 0.1
    assert arm.read(0x04).velocity < -0.05


def test_holding_modes_hold_and_position_mode_moves() -> None:
    arm = MujocoArm(payload="weights")
    arm.set_joint_positions(R2)
    arm.advance(2.0)  # STANDBY holds
    np.testing.assert_allclose(arm.joint_positions(), R2, atol=0.01)
    target = np.array(R1)
    for dev, value in zip(CONTROLLED_DEVICE_IDS, target, strict=True):
        arm.set_setpoint(dev, Mode.POSITION, float(value))
    arm.advance(4.0)
    np.testing.assert_allclose(arm.joint_positions(), target, atol=0.01)
    assert np.all(np.abs(arm.joint_velocities()) < 0.02)
    # velocity mode is clamped at the velocity limit
    arm.set_setpoint(0x05, Mode.VELOCITY, 5.0)
    arm.advance(1.0)
    assert arm.joint_velocities()[0] == pytest.approx(NOMINAL.velocity_limit[0], rel=0.05)
    # DISABLE ignores control packets; the jaws move within their range
    arm.set_mode(0x05, Mode.DISABLE)
    arm.set_setpoint(0x05, Mode.CURRENT, 100.0)
    assert arm.mode(0x05) == Mode.DISABLE
    arm.set_setpoint(JAW_DEVICE_ID, Mode.VELOCITY, 3.0)
    arm.advance(10.0)
    assert arm.read(JAW_DEVICE_ID).position == pytest.approx(NOMINAL.jaw_max_mm)


def test_measurements_are_quantised_and_velocity_is_an_encoder_difference() -> None:
    arm = MujocoArm(seed=5)
    arm.set_joint_positions(R1, (0.3, 0.0, 0.0, 0.0))
    for dev in CONTROLLED_DEVICE_IDS:
        arm.set_setpoint(dev, Mode.VELOCITY, 0.3 if dev == 0x05 else 0.0)
    arm.advance(1.0)
    res = NOMINAL.encoder_resolution
    readings = [arm.read(dev) for dev in CONTROLLED_DEVICE_IDS]
    for reading in readings:
        assert reading.position / res == pytest.approx(round(reading.position / res), abs=1e-9)
    assert readings[0].velocity == pytest.approx(0.3, abs=res / NOMINAL.velocity_window + 0.01)
    np.testing.assert_allclose([r.position for r in readings], arm.joint_positions(), atol=2 * res)
    assert abs(readings[0].current_ma) < NOMINAL.current_limit_ma[0]


# --- randomisation ---------------------------------------------------------------------------------------------------
def test_randomisation_is_seeded_and_within_ranges() -> None:
    assert ArmParams.randomised(11) == ArmParams.randomised(11)
    assert ArmParams.randomised(11) != ArmParams.randomised(12)
    assert ArmParams.randomised(11, scale=0.0) == NOMINAL
    n = np.asarray
    for seed in range(30):
        p = ArmParams.randomised(seed)
        assert np.all(np.abs(n(p.link_mass) / n(NOMINAL.link_mass) - 1) <= 0.05 + 1e-12)  # ±5%
        assert np.all(np.abs(n(p.link_volume) / n(NOMINAL.link_volume) - 1) <= 0.10 + 1e-12)  # ±10%
        assert np.all(np.abs(n(p.link_com) - n(NOMINAL.link_com)) <= 3e-3 + 1e-12)  # ±3 mm
        ratio = n(p.link_inertia) / n(NOMINAL.link_inertia)
        assert np.all(np.abs(ratio - 1) <= 0.20 + 1e-12)
        arm_ratio = n(p.armature) / n(NOMINAL.armature)
        assert np.all((arm_ratio >= 1 / 3 - 1e-12) & (arm_ratio <= 3 + 1e-12))  # ×/÷3
        fv_lo, fv_hi = n(VISCOUS_FRICTION_RANGE).T  # §2.4: both unit readings of the identification
        assert np.all((n(p.viscous_friction) >= fv_lo) & (n(p.viscous_friction) <= fv_hi))
        fc_max = n([3.0, 3.0, 3.0, 2.0]) * n(NOMINAL.coulomb_friction)  # §2.4 0–0.9 N·m; B 0–0.2
        assert np.all((n(p.coulomb_friction) >= 0) & (n(p.coulomb_friction) <= fc_max + 1e-12))
        tpa = n(p.torque_per_amp)
        assert np.all((tpa[:3] >= 11.0) & (tpa[:3] <= 23.5)) and 3.8 <= tpa[3] <= 9.22  # §2.3 11–23.5 N·m/A
        assert np.all((n(p.torque_limit[:3]) >= 9.0) & (n(p.torque_limit[:3]) <= 10.0))
        assert 1.4 <= p.torque_limit[3] <= 2.8  # §2.3: the 200–400 mA clamps used on real wrists
        assert 15.0 <= p.supply_voltage <= 24.0
        assert 997.0 <= p.water_density <= 1025.0
        assert p.position_min == NOMINAL.position_min and p.position_max == NOMINAL.position_max
    for seed in range(5):  # every draw is a valid MuJoCo model
        MujocoArm(params=ArmParams.randomised(seed, scale=1.5), payload="weights").advance(0.1)


def test_nominal_actuator_map_agrees_with_the_driver() -> None:
    for k, name in enumerate(CONTROLLED_JOINTS):
        spec = joint_by_name(name)
        assert NOMINAL.torque_per_amp[k] == spec.torque_per_amp
        assert NOMINAL.current_limit_ma[k] == spec.current_limit_ma
        assert (NOMINAL.position_min[k], NOMINAL.position_max[k]) == (spec.position_min, spec.position_max)
    np.testing.assert_allclose(NOMINAL.omega_max, [0.737, 0.737, 0.737, 0.809], atol=2e-3)  # §1.5
