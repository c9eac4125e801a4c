"""The PID baseline (mpc/pid.py): integral action on every error (no window), anti-windup by saturation only,
the optional unloaded-gravity feed-forward, and its configuration file (reach_nnmpc/data/pid.yaml)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.pid import JointPID, PIDConfig, PIDGains, load_pid_config

BOUND = 6.0


def _gains(anti_windup: str = "clamp", ki: float = 8.0) -> PIDGains:
    return PIDGains((5.0,), (ki,), (1.0,), (-BOUND,), (BOUND,), anti_windup, 0.2)


def _joint(pid: JointPID, load: float, target: float, seconds: float, dt: float = 0.05) -> np.ndarray:
    """One joint, J q̈ = u − b q̇ − load, integrated finely between PID samples; q at every sample."""
    q, w, out = 0.0, 0.0, []
    inertia, damping, steps = 0.2, 2.0, 50
    for _ in range(round(seconds / dt)):
        u = float(pid.step([q], [w], [target], dt)[0])
        for _ in range(steps):
            w += (u - damping * w - load) / inertia * dt / steps
            q += w * dt / steps
        out.append(q)
    return np.asarray(out)


@pytest.mark.parametrize("anti_windup", ["clamp", "back_calculation"])
@pytest.mark.parametrize("load", [0.0, 1.5, -3.0, 4.5])
def test_any_constant_load_leaves_no_steady_state_error(anti_windup: str, load: float) -> None:
    # a linear joint: the integral must drive the error to zero whatever the load (the old 0.1 rad window left
    # load/Kp of error whenever that exceeded the window: 0.9 rad at 4.5 N·m)
    q = _joint(JointPID(_gains(anti_windup)), load, 0.5, 30.0)
    assert abs(q[-1] - 0.5) < 1e-4


def test_large_errors_integrate_too() -> None:
    pid = JointPID(_gains())
    pid.step([0.0], [0.0], [0.4], 0.05)  # |e| = 0.4 rad, output 2 N·m: not saturated
    assert pid.integral[0] == pytest.approx(0.4 * 0.05)


@pytest.mark.parametrize("anti_windup", ["clamp", "back_calculation"])
def test_saturation_limits_the_windup(anti_windup: str) -> None:
    pid = JointPID(_gains(anti_windup))
    for _ in range(400):  # 20 s pushing against the bound
        u = pid.step([0.0], [0.0], [5.0], 0.05)
        assert abs(u[0]) <= BOUND + 1e-12
    # the integral never holds more than the torque range, and a saturated output stops feeding it
    assert abs(pid.gains.ki[0] * pid.integral[0]) <= 2 * BOUND + 1e-9
    kp, ki, e = pid.gains.kp[0], pid.gains.ki[0], 5.0
    if anti_windup == "clamp":
        assert pid.integral[0] == pytest.approx(0.0)  # saturated from the first step: never advanced
        # once the target is reached the output leaves the bound at once (no wound-up integral to unwind)
        assert abs(pid.step([5.0], [0.0], [5.0], 0.05)[0]) < BOUND
    else:
        # tracking settles where dI/dt = e + (u_max − u)/(Ki·Tt) = 0: Ki·I = u_max − Kp·e + Ki·Tt·e
        expected = BOUND - kp * e + ki * pid.gains.tracking_time * e
        assert ki * pid.integral[0] == pytest.approx(max(expected, -2 * BOUND), rel=1e-6)


def test_gravity_feedforward_is_added_and_clamped() -> None:
    pid = JointPID(PIDGains.default(), gravity=lambda q: np.array([0.0, 1.0, 0.2, 0.0]))
    np.testing.assert_allclose(pid.step(np.ones(4), np.zeros(4), np.ones(4), 0.05), [0.0, 1.0, 0.2, 0.0])
    pid = JointPID(PIDGains.default(), gravity=lambda q: np.array([0.0, 50.0, 0.0, 0.0]))
    assert pid.step(np.ones(4), np.zeros(4), np.ones(4), 0.05)[1] == pytest.approx(MPCConfig().u_max[1])


def test_the_packaged_config_loads_and_matches_the_bounds() -> None:
    cfg = load_pid_config()
    gains = cfg.gains(MPCConfig())
    assert len(gains.kp) == 4 and gains.u_max == MPCConfig().u_max and gains.anti_windup in ("clamp",
                                                                                             "back_calculation")
    assert isinstance(cfg.gravity_feedforward, bool)


@pytest.mark.parametrize(("text", "match"), [
    ("kp: [1, 2]\n", "kp has 2 values|ki has"),
    ("kp: [1, 2, 3, 4]\nki: [1, 2, 3, 4]\nkd: [1, 2, 3, -4]\n", ">= 0"),
    ("anti_windup: integrate_less\n", "anti_windup"),
    ("gain: 3\n", "unknown keys"),
    ("gravity_feedforward: maybe\n", "gravity_feedforward"),
    ("- just a list\n", "mapping"),
    ("kp: [1, 2, 3\n", "not YAML"),
])
def test_a_bad_config_file_is_a_one_line_error(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "pid.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ValueError, match=match) as info:
        load_pid_config(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)
    with pytest.raises(ValueError, match="No such file"):
        load_pid_config(tmp_path / "missing.yaml")


def test_a_config_round_trips(tmp_path: Path) -> None:
    import yaml

    cfg = PIDConfig((1.0, 2.0, 3.0, 4.0), (0.5,) * 4, (0.1,) * 4, "back_calculation", 0.3, True)
    path = tmp_path / "pid.yaml"
    path.write_text(yaml.safe_dump(cfg.as_dict()), encoding="utf-8")
    assert load_pid_config(path) == cfg
