"""The moving base (sim/base_motion.py, docs/physics.md §6.2): gravity and buoyancy turn and scale under the arm.

The independent computation is sim/statics.py (numpy, point loads), not MuJoCo.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from reach_nnmpc.driver.protocol import Mode
from reach_nnmpc.sim import statics
from reach_nnmpc.sim.base_motion import MAX_HEAVE, MAX_TILT, BaseMotion, Oscillation, parse_base_motion
from reach_nnmpc.sim.mujoco_arm import CONTROLLED_DEVICE_IDS, MujocoArm
from reach_nnmpc.sim.params import ArmParams
from reach_nnmpc.sim.payloads import load_payload

POSE = (2.2, 1.9, 1.4, 1.0)
CONSTANT_TILT = BaseMotion(roll=Oscillation(math.radians(8.0), 0.0, math.pi / 2),
                           pitch=Oscillation(math.radians(-6.0), 0.0, math.pi / 2))


def _drive(arm: MujocoArm, seed: int) -> np.ndarray:
    """Random CURRENT commands for 2 s; the true joint positions every period."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(40):
        for dev, limit in zip(CONTROLLED_DEVICE_IDS, arm.params.current_limit_ma, strict=True):
            arm.set_setpoint(dev, Mode.CURRENT, float(rng.uniform(-0.6, 0.6)) * limit)
        arm.advance(0.05)
        out.append(np.r_[arm.joint_positions(), arm.joint_velocities(), arm.read(0x04).position])
    return np.array(out)


def test_a_still_base_is_bit_for_bit_the_fixed_base() -> None:
    params = ArmParams.randomised(5)
    fixed = MujocoArm(params, "wrench", seed=2)
    still = MujocoArm(params, "wrench", seed=2, base_motion=BaseMotion())
    zero_amplitude = MujocoArm(params, "wrench", seed=2, base_motion=BaseMotion(roll=Oscillation(0.0, 0.3)))
    for arm in (fixed, still, zero_amplitude):
        arm.set_joint_positions(POSE)
    runs = [_drive(arm, 9) for arm in (fixed, still, zero_amplitude)]
    assert np.array_equal(runs[0], runs[1]) and np.array_equal(runs[0], runs[2])
    assert tuple(still.model.opt.gravity) == (0.0, 0.0, -params.gravity)


@pytest.mark.parametrize("mount", ["upright", "inverted"])
def test_holding_torque_follows_the_tilted_gravity(mount: str) -> None:
    params = ArmParams.randomised(3, mount=mount)  # type: ignore[arg-type]
    payload = load_payload("wrench")
    motion = BaseMotion(Oscillation(math.radians(10.0), 0.3), Oscillation(math.radians(9.0), 0.2, 1.0),
                        Oscillation(0.1, 0.5, 2.0))
    arm = MujocoArm(params, payload, base_motion=motion)
    fixed = MujocoArm(params, payload)
    poses = np.random.default_rng(4).uniform(params.position_min, params.position_max, (6, 4))
    biggest_change = 0.0
    for _ in range(8):
        arm.advance(0.4)  # the gravity of the present time, whatever the physics did meanwhile
        g_vehicle = motion.gravity(arm.time, params.gravity)
        for q in poses:
            mine = arm.holding_torque(q)
            np.testing.assert_allclose(mine, statics.holding_torque(q, params, payload, gravity=g_vehicle),
                                       atol=1e-9)
            biggest_change = max(biggest_change, float(np.max(np.abs(mine - fixed.holding_torque(q)))))
    # a ±10° tilt moves the static torque by tenths of a N·m (the check above would catch a gravity left untouched)
    assert biggest_change > 0.1


def test_an_arm_at_rest_stays_there_with_the_tilted_holding_current_only() -> None:
    """Without Coulomb friction and dead-band, the tilted holding current holds the arm; the upright one does not."""
    params = dataclasses.replace(ArmParams.nominal(), coulomb_friction=(0.0,) * 4, current_deadband_ma=(0.0,) * 4,
                                 encoder_noise=0.0)
    drift = {}
    for label, use_tilt in (("tilted", True), ("upright", False)):
        arm = MujocoArm(params, "weights", base_motion=CONSTANT_TILT)
        arm.set_joint_positions(POSE)
        load = arm.holding_torque(POSE) if use_tilt else MujocoArm(params, "weights").holding_torque(POSE)
        for dev, tau, tpa in zip(CONTROLLED_DEVICE_IDS, load, params.torque_per_amp, strict=True):
            arm.set_setpoint(dev, Mode.CURRENT, float(tau) / tpa * 1000.0)
        arm.advance(2.0)
        drift[label] = float(np.max(np.abs(arm.joint_positions() - POSE)))
    assert drift["tilted"] < 2e-3, drift
    assert drift["upright"] > 0.02, drift


def test_gravity_vector_geometry() -> None:
    g = 9.81
    roll = BaseMotion(roll=Oscillation(math.radians(10.0), 0.0, math.pi / 2)).gravity(0.0, g)
    np.testing.assert_allclose(roll, [0.0, -g * math.sin(math.radians(10.0)), -g * math.cos(math.radians(10.0))])
    pitch = BaseMotion(pitch=Oscillation(math.radians(10.0), 0.0, math.pi / 2)).gravity(0.0, g)
    np.testing.assert_allclose(pitch, [g * math.sin(math.radians(10.0)), 0.0, -g * math.cos(math.radians(10.0))])
    heave = BaseMotion(heave=Oscillation(0.1, 0.5, -math.pi / 2))  # at t = 0 the vehicle is lowest, accelerating up
    np.testing.assert_allclose(heave.gravity(0.0, g), [0.0, 0.0, -(g + 0.1 * math.pi**2)])
    assert BaseMotion().gravity(3.0, g).tolist() == [0.0, 0.0, -g]


def test_random_motion_is_reproducible_and_within_its_ranges() -> None:
    assert BaseMotion.random(7) == BaseMotion.random(7) != BaseMotion.random(8)
    for seed in range(50):
        m = BaseMotion.random(seed)
        for osc, top in ((m.roll, MAX_TILT), (m.pitch, MAX_TILT), (m.heave, MAX_HEAVE)):
            assert 0.0 <= osc.amplitude <= top and 0.1 <= osc.frequency <= 0.5 and 0 <= osc.phase < 2 * math.pi
        assert BaseMotion.from_dict(m.as_dict()) == m
        tilt = max(math.acos(-m.gravity(t)[2] / np.linalg.norm(m.gravity(t))) for t in np.linspace(0, 20, 201))
        assert tilt <= math.hypot(MAX_TILT, MAX_TILT) + 1e-9


def test_parse_base_motion() -> None:
    assert parse_base_motion("none") is None and parse_base_motion("") is None and parse_base_motion(None) is None
    assert parse_base_motion("random", seed=4) == BaseMotion.random(4)
    assert parse_base_motion("random:9") == BaseMotion.random(9)
    m = parse_base_motion("roll=10@0.2,heave=0.05@0.4")
    assert m is not None and m.roll == Oscillation(math.radians(10.0), 0.2) and m.heave == Oscillation(0.05, 0.4)
    assert m.pitch.is_still and "roll ±10° at 0.2 Hz" in m.describe()


@pytest.mark.parametrize("bad", ["wobble", "roll=10", "roll=x@1", "roll=10@-1", "random:x", "roll=1@1,roll=2@1",
                                 "roll=120@0.1"])
def test_parse_base_motion_rejects_bad_input_with_one_line(bad: str) -> None:
    with pytest.raises(ValueError) as info:
        parse_base_motion(bad)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("command", [["demo", "--duration", "1"], ["sim", "serve"]])
def test_commands_reject_a_bad_base_motion_before_starting(command: list[str], tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    from reach_nnmpc.cli import main

    out = tmp_path / "demo"
    extra = ["--out", str(out)] if command[0] == "demo" else ["--link", str(tmp_path / "tty")]
    assert main([*command, *extra, "--base-motion", "wobble"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "base motion 'wobble'" in err
    assert not out.exists() and not (tmp_path / "tty").exists()
