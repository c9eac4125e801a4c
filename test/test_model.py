"""The delta-state MLP: torch module, numpy fast path, model file, datasets from bags, training, evaluation."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

torch = pytest.importorskip("torch")

from reach_nnmpc.arm import CONTROLLED_JOINTS  # noqa: E402
from reach_nnmpc.model.bag_arrays import DatasetError, DatasetOptions, hold_commands  # noqa: E402
from reach_nnmpc.model.dataset import TransitionDataset  # noqa: E402
from reach_nnmpc.model.evaluate import evaluate  # noqa: E402
from reach_nnmpc.model.fast import FastMLP  # noqa: E402
from reach_nnmpc.model.mlp import DeltaStateMLP  # noqa: E402
from reach_nnmpc.model.modelfile import (  # noqa: E402
    FORMAT_VERSION,
    ModelFileError,
    load_model,
    packaged_model_path,
    save_model,
)
from reach_nnmpc.model.train import TrainConfig, train_model  # noqa: E402

torch.set_num_threads(1)
DT = 0.05
ALL_JOINTS = ("axis_e", "axis_d", "axis_c", "axis_b", "axis_a")


# --- helpers ---------------------------------------------------------------------------------------------------
def synthetic(m: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A damped 4-joint toy arm under random held torques, sampled at DT: (t, q, dq, u)."""
    rng = np.random.default_rng(seed)
    n = 4
    centre = np.array([3.0, 1.7, 1.6, 1.6])
    umax = np.array([9.0, 9.0, 9.0, 0.6])
    inertia = np.array([0.3, 0.25, 0.1, 0.02])
    x, v, cur = centre.copy(), np.zeros(n), np.zeros(n)
    q, dq, u = np.zeros((m, n)), np.zeros((m, n)), np.zeros((m, n))
    for k in range(m):
        if k % 10 == 0:
            cur = rng.uniform(-0.4, 0.4, n) * umax
        cmd = cur - 0.6 * (x - centre) * umax
        q[k], dq[k], u[k] = x, v, cmd
        for _ in range(5):
            acc = (cmd - 3.0 * np.sin(x) * np.array([0.0, 1.0, 0.5, 0.0]) - 2.0 * v - 5.0 * v * np.abs(v)) / inertia
            v = v + acc * DT / 5
            x = x + v * DT / 5
    return np.arange(m) * DT, q, dq, u


def random_module(seed: int = 0, **kw: object) -> DeltaStateMLP:
    torch.manual_seed(seed)
    module = DeltaStateMLP(**kw)  # type: ignore[arg-type]
    t, q, dq, u = synthetic(400, seed)
    ds = TransitionDataset.from_arrays(t, q, dq, u)
    module.fit_normalisation(ds.inputs, ds.target)
    with torch.no_grad():  # make the output non-trivial (not all near the offset)
        module.head.weight.mul_(20.0)
    return module


def write_bag(path: Path, t: npt.ArrayLike, q: np.ndarray, dq: np.ndarray, u: np.ndarray, *,
              names: tuple[str, ...] = ALL_JOINTS, command_topic: str = "/driver_node/applied_effort",
              with_commands: bool = True, with_states: bool = True, command_delay: float = 0.005,
              command_sync: str | None = None) -> Path:
    """A small bag as the logger would write it: JointState (all five joints) + held commands."""
    pytest.importorskip("rclpy")
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from reach_nnmpc.recording.writer import BagWriter

    times = np.asarray(t, dtype=float)
    with BagWriter(path) as bag:
        if command_sync is not None:  # the driver's /diagnostics, which tells how commands were timed
            from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

            bag.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
            status = DiagnosticStatus(name="reach_nnmpc/driver", values=[KeyValue(key="command_sync",
                                                                                    value=command_sync)])
            bag.write("/diagnostics", serialize_message(DiagnosticArray(status=[status])), round(1000.0 * 1e9))
        if with_states:
            bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        if with_commands:
            bag.add_topic(command_topic, "std_msgs/msg/Float64MultiArray")
        for k, tk in enumerate(times):
            ns = round((1000.0 + tk) * 1e9)
            if with_states:
                msg = JointState()
                msg.header.stamp.sec = int(1000 + tk)
                msg.header.stamp.nanosec = int(((1000 + tk) % 1) * 1e9)
                msg.name = list(names)
                extra = len(names) - q.shape[1]
                msg.position = [*map(float, q[k]), *([0.01] * extra)]
                msg.velocity = [*map(float, dq[k]), *([0.0] * extra)]
                msg.effort = [0.0] * len(names)
                bag.write("/joint_states", serialize_message(msg), ns)
            if with_commands:
                cmd = Float64MultiArray(data=[float(v) for v in u[k]])
                bag.write(command_topic, serialize_message(cmd), ns + int(command_delay * 1e9))
    return path


# --- module and fast path --------------------------------------------------------------------------------------
def test_shapes_and_defaults() -> None:
    m = DeltaStateMLP()
    assert m.n_inputs == 12 and m.n_outputs == 8 and m.hidden == (25, 25) and m.activation == "relu"
    assert m.joint_names == CONTROLLED_JOINTS and m.dt == DT
    shapes = [tuple(layer.weight.shape) for layer in m.linear_layers()]
    assert shapes == [(25, 12), (25, 25), (8, 25)]
    assert all(p.dtype == torch.float64 for p in m.parameters())
    x, u = torch.zeros(3, 5, 8, dtype=torch.float64), torch.zeros(3, 5, 4, dtype=torch.float64)
    assert m.step(x, u).shape == (3, 5, 8)
    f = FastMLP.from_module(m)
    assert f.step(np.zeros(8), np.zeros(4)).shape == (8,)
    assert f.step(np.zeros((7, 8)), np.zeros((7, 4))).shape == (7, 8)
    xn, a, b = f.step_jacobian(np.zeros(8), np.zeros(4))
    assert xn.shape == (8,) and a.shape == (8, 8) and b.shape == (8, 4)
    m3 = DeltaStateMLP(n_joints=3, hidden=(10, 12, 9), activation="tanh")
    assert [tuple(layer.weight.shape) for layer in m3.linear_layers()] == [(10, 9), (12, 10), (9, 12), (6, 9)]
    with pytest.raises(ValueError):
        DeltaStateMLP(activation="sigmoid-ish")


def test_normalisation_round_trip() -> None:
    t, q, dq, u = synthetic(600)
    ds = TransitionDataset.from_arrays(t, q, dq, u)
    m = DeltaStateMLP()
    m.fit_normalisation(ds.inputs, ds.target)
    x_in = torch.from_numpy(ds.inputs)
    y = torch.from_numpy(ds.target)
    z = m.normalise_inputs(x_in)
    assert torch.allclose(z.mean(0), torch.zeros(12, dtype=torch.float64), atol=1e-9)
    assert torch.allclose(z.std(0), torch.ones(12, dtype=torch.float64), atol=1e-9)
    yn = m.normalise_targets(y)
    assert float(yn.abs().max()) < 1.0  # inside tanh's range
    assert torch.allclose(m.denormalise_targets(yn), y, atol=1e-15, rtol=0)
    # the buffers travel with the state dict
    m2 = DeltaStateMLP()
    m2.load_state_dict(m.state_dict())
    assert torch.equal(m2.input_std, m.input_std) and torch.equal(m2.output_scale, m.output_scale)


@pytest.mark.parametrize(("activation", "hidden"), [("relu", (25, 25)), ("tanh", (16,)), ("softplus", (8, 9, 10))])
def test_fast_path_equals_torch(activation: str, hidden: tuple[int, ...]) -> None:
    m = random_module(1, hidden=hidden, activation=activation)
    f = FastMLP.from_module(m)
    rng = np.random.default_rng(2)
    _t, q, dq, u = synthetic(300, 3)
    x = np.concatenate([q, dq], axis=1)
    x = x + rng.normal(scale=0.1, size=x.shape)
    with torch.no_grad():
        ref = m.step(torch.from_numpy(x), torch.from_numpy(u)).numpy()
    assert np.max(np.abs(f.step(x, u) - ref)) < 1e-9  # batched
    assert np.max(np.abs(f.step(x.reshape(10, 30, 8), u.reshape(10, 30, 4)) - ref.reshape(10, 30, 8))) < 1e-9
    for k in range(0, 300, 37):  # single
        assert np.max(np.abs(f.step(x[k], u[k]) - ref[k])) < 1e-9
        assert np.max(np.abs(f.delta(x[k], u[k]) - (ref[k] - x[k]))) < 1e-9
    assert np.max(np.abs(ref - x)) > 1e-3  # the comparison is not trivial


@pytest.mark.parametrize("activation", ["relu", "tanh", "softplus"])
def test_jacobian_equals_autograd(activation: str) -> None:
    m = random_module(4, activation=activation)
    f = FastMLP.from_module(m)
    _t, q, dq, u = synthetic(200, 5)
    xs = np.concatenate([q, dq], axis=1)
    worst = 0.0
    for k in range(0, 200, 23):
        x_t, u_t = torch.from_numpy(xs[k]), torch.from_numpy(u[k])
        ja, jb = torch.autograd.functional.jacobian(m.step, (x_t, u_t))
        x_next, a, b = f.step_jacobian(xs[k], u[k])
        with torch.no_grad():
            assert np.max(np.abs(x_next - m.step(x_t, u_t).numpy())) < 1e-9
        assert np.max(np.abs(a - ja.numpy())) < 1e-8
        assert np.max(np.abs(b - jb.numpy())) < 1e-8
        worst = max(worst, float(np.max(np.abs(b))))
    assert worst > 1e-4  # non-trivial B
    # batched Jacobians equal the single ones
    _xb, ab, bb = f.step_jacobian(xs[:6], u[:6])
    for k in range(6):
        _x1, a1, b1 = f.step_jacobian(xs[k], u[k])
        assert np.allclose(ab[k], a1, atol=1e-14) and np.allclose(bb[k], b1, atol=1e-14)


def test_rollout_matches_repeated_steps() -> None:
    f = FastMLP.from_module(random_module(6))
    _t, q, dq, u = synthetic(50, 6)
    x0 = np.concatenate([q[0], dq[0]])
    traj = f.rollout(x0, u[:7])
    x = x0
    for k in range(7):
        x = f.step(x, u[k])
        assert np.array_equal(traj[k + 1], x)


# --- model file ------------------------------------------------------------------------------------------------
def test_save_load_round_trip(tmp_path: Path) -> None:
    m = random_module(7)
    path = save_model(tmp_path / "m.npz", m, data_fingerprint="sha256:" + "0" * 64, data_sources=["a", "b"],
                      samples={"train": 5}, metrics={"val_loss": np.float64(0.5), "rmse": np.array([1.0, 2.0])},
                      training={"seed": 3})
    mf = load_model(path, expect_joints=CONTROLLED_JOINTS, expect_dt=0.05)
    md = mf.metadata
    assert md["format_version"] == FORMAT_VERSION and md["joint_names"] == list(CONTROLLED_JOINTS)
    assert md["dt"] == 0.05 and md["architecture"]["hidden"] == [25, 25]
    assert md["training_data"]["fingerprint"].startswith("sha256:") and md["metrics"]["rmse"] == [1.0, 2.0]
    f0 = FastMLP.from_module(m)
    for w0, w1 in zip(f0.weights, mf.fast.weights, strict=True):
        assert np.array_equal(w0, w1)
    _t, q, dq, u = synthetic(40, 8)
    x = np.concatenate([q, dq], axis=1)
    assert np.array_equal(mf.fast.step(x, u), f0.step(x, u))
    with torch.no_grad():
        assert torch.equal(mf.module.step(torch.from_numpy(x), torch.from_numpy(u)),
                           m.step(torch.from_numpy(x), torch.from_numpy(u)))
    # saving the FastMLP gives the same parameters
    p2 = save_model(tmp_path / "f.npz", mf.fast)
    assert np.array_equal(load_model(p2).fast.step(x, u), f0.step(x, u))


def test_model_file_errors(tmp_path: Path) -> None:
    good = save_model(tmp_path / "good.npz", random_module(9))
    with pytest.raises(ModelFileError, match="does not exist"):
        load_model(tmp_path / "missing.npz")
    raw = bytearray(good.read_bytes())
    (tmp_path / "garbage.npz").write_bytes(b"not a model at all")
    with pytest.raises(ModelFileError, match="corrupt"):
        load_model(tmp_path / "garbage.npz")
    flipped = bytearray(raw)
    for i in range(len(flipped) // 3, len(flipped) // 3 + 40):
        flipped[i] ^= 0x5A
    (tmp_path / "flipped.npz").write_bytes(bytes(flipped))
    with pytest.raises(ModelFileError, match="corrupt"):
        load_model(tmp_path / "flipped.npz")
    (tmp_path / "truncated.npz").write_bytes(bytes(raw[: len(raw) // 2]))
    with pytest.raises(ModelFileError, match="corrupt"):
        load_model(tmp_path / "truncated.npz")
    with pytest.raises(ModelFileError, match="joints"):
        load_model(good, expect_joints=("axis_a", "axis_b", "axis_c", "axis_d"))
    with pytest.raises(ModelFileError, match="dt"):
        load_model(good, expect_dt=0.02)
    assert isinstance(ModelFileError("x"), ValueError)

    def rewrite(name: str, edit_meta: object = None, edit_arrays: object = None) -> Path:
        with np.load(good, allow_pickle=False) as npz:
            data = {k: npz[k] for k in npz.files}
        meta = json.loads(str(data.pop("metadata_json")[()]))
        if callable(edit_meta):
            edit_meta(meta)
        if callable(edit_arrays):
            edit_arrays(data)
        out = tmp_path / name
        np.savez(out, metadata_json=np.array(json.dumps(meta)), **data)
        return out

    with pytest.raises(ModelFileError, match="format version 99"):
        load_model(rewrite("v99.npz", lambda md: md.update(format_version=99)))
    with pytest.raises(ModelFileError, match="layer 1"):
        load_model(rewrite("shape.npz", edit_arrays=lambda d: d.update(layer1_weight=np.zeros((25, 24)),
                                                                       layer1_bias=np.zeros(25))))
    with pytest.raises(ModelFileError, match="joint names"):
        load_model(rewrite("names.npz", lambda md: md.update(joint_names=["a", "b", "c"])))
    with pytest.raises(ModelFileError, match="checksum"):
        load_model(rewrite("edited.npz", edit_arrays=lambda d: d.update(layer0_bias=d["layer0_bias"] + 1e-3)))


# --- datasets --------------------------------------------------------------------------------------------------
def test_dataset_from_arrays_pairs_and_gaps() -> None:
    t, q, dq, u = synthetic(400)
    t = t.copy()
    t[200:] += 0.3  # a small gap: two segments
    ds = TransitionDataset.from_arrays(t, q, dq, u)
    assert len(ds) == 398 and len(np.unique(ds.segment)) == 2
    np.testing.assert_array_equal(ds.target[0], np.concatenate([q[1] - q[0], dq[1] - dq[0]]))
    np.testing.assert_array_equal(ds.u[5], u[5])
    starts = ds.window_starts(7)
    assert len(starts) == (199 - 6) + (199 - 6)
    t2 = t.copy()
    t2[300:] += 5.0
    with pytest.raises(DatasetError, match=r"gap of 5\.050 s"):
        TransitionDataset.from_arrays(t2, q, dq, u)
    jitter = np.cumsum(np.where(np.arange(400) % 2, 0.02, 0.08))  # every pair off the period
    with pytest.raises(DatasetError, match="usable"):
        TransitionDataset.from_arrays(jitter, q, dq, u)
    with pytest.raises(DatasetError, match="shape"):
        TransitionDataset.from_arrays(t, q[:, :3], dq, u)


def test_hold_commands() -> None:
    ts = np.array([0.0, 0.05, 0.10, 0.15, 0.20])
    tc = np.array([0.004, 0.056, 0.154])
    uc = np.array([[1.0], [2.0], [3.0]])
    held = hold_commands(ts, tc, uc, DatasetOptions(hold="interval", max_command_age=0.15))
    np.testing.assert_array_equal(held[:, 0], [1.0, 2.0, 2.0, 3.0, 3.0])
    held = hold_commands(ts, tc, uc, DatasetOptions(hold="state", max_command_age=0.15))
    assert np.isnan(held[0, 0])
    np.testing.assert_array_equal(held[1:, 0], [1.0, 2.0, 2.0, 3.0])
    stale = hold_commands(np.array([0.0, 0.05, 0.5]), tc[:1], uc[:1], DatasetOptions(max_command_age=0.1))
    assert not np.isnan(stale[0, 0]) and np.isnan(stale[2, 0])


def test_time_block_split_has_no_leakage() -> None:
    t, q, dq, u = synthetic(2000)
    a = TransitionDataset.from_arrays(t, q, dq, u, source="a")
    b = TransitionDataset.from_arrays(t[:900], q[:900], dq[:900], u[:900], source="b")
    from reach_nnmpc.model.dataset import concatenate

    ds = concatenate([a, b])
    guard = 10
    train, val = ds.split(n_blocks=10, val_every=5, guard=guard)
    assert len(np.intersect1d(train, val)) == 0
    assert 0.15 < len(val) / len(ds) < 0.25 and len(train) > 0.7 * len(ds)
    for src in (0, 1):
        tr = ds.t[train[ds.source[train] == src]]
        va = ds.t[val[ds.source[val] == src]]
        assert len(va) > 0
        gap = np.min(np.abs(tr[:, None] - va[None, :]))
        assert gap > guard * DT  # no training sample (nor its next state) within the guard of a validation one
    # validation samples come in contiguous blocks, a 7-step rollout fits inside them
    assert len(ds.subset(val).window_starts(7)) > 0.8 * len(val)


def test_dataset_from_bag(tmp_path: Path) -> None:
    t, q, dq, u = synthetic(300)
    bag = write_bag(tmp_path / "bag", t, q, dq, u)
    ds = TransitionDataset.from_bags([bag])
    assert ds.joint_names == CONTROLLED_JOINTS and len(ds) == 299
    np.testing.assert_allclose(ds.x[:, :4], q[:299], atol=0)
    np.testing.assert_allclose(ds.x[:, 4:], dq[:299], atol=0)
    np.testing.assert_allclose(ds.u, u[:299], atol=0)  # the command sent after reading state k drives k → k+1
    np.testing.assert_allclose(ds.target[:, 4:], dq[1:300] - dq[:299], atol=1e-15)
    assert ds.fingerprint() == TransitionDataset.from_bags([bag]).fingerprint()
    # falls back to the controller's commands when the driver's applied effort is not recorded
    bag2 = write_bag(tmp_path / "bag2", t, q, dq, u, command_topic="/effort_controller/commands")
    assert len(TransitionDataset.from_bags([bag2])) == 299


def test_dataset_bag_errors(tmp_path: Path) -> None:
    t, q, dq, u = synthetic(120)
    with pytest.raises(DatasetError, match="no /joint_states"):
        TransitionDataset.from_bags([write_bag(tmp_path / "nostates", t, q, dq, u, with_states=False)])
    with pytest.raises(DatasetError, match="no command topic"):
        TransitionDataset.from_bags([write_bag(tmp_path / "nocmd", t, q, dq, u, with_commands=False)])
    other = ("joint1", "joint2", "joint3", "joint4")
    with pytest.raises(DatasetError, match=r"missing \['axis_e'"):
        TransitionDataset.from_bags([write_bag(tmp_path / "names", t, q, dq, u, names=other)])
    u5 = np.concatenate([u, u[:, :1]], axis=1)
    with pytest.raises(DatasetError, match="5 values, expected 4"):
        TransitionDataset.from_bags([write_bag(tmp_path / "len", t, q, dq, u5)])
    tg = t.copy()
    tg[60:] += 3.0
    with pytest.raises(DatasetError, match=r"gap of 3\.05"):
        TransitionDataset.from_bags([write_bag(tmp_path / "gap", tg, q, dq, u)])
    with pytest.raises(DatasetError, match="does not exist"):
        TransitionDataset.from_bags([tmp_path / "nothing"])


# --- training and evaluation -----------------------------------------------------------------------------------
def test_training_is_deterministic_and_beats_baselines() -> None:
    t, q, dq, u = synthetic(2500)
    ds = TransitionDataset.from_arrays(t, q, dq, u)
    cfg = TrainConfig(epochs=15, batch_size=64, seed=11, progress=False, threads=1)
    r1 = train_model(ds, cfg)
    r2 = train_model(ds, cfg)
    for (k1, v1), (k2, v2) in zip(r1.module.state_dict().items(), r2.module.state_dict().items(), strict=True):
        assert k1 == k2 and torch.equal(v1, v2), k1
    r3 = train_model(ds, TrainConfig(epochs=2, batch_size=64, seed=12, progress=False, threads=1))
    assert not torch.equal(r3.module.head.weight, r1.module.head.weight)
    assert r1.metrics["val_samples"] > 0 and r1.metrics["best_epoch"] >= 1
    t, q, dq, u = synthetic(800, seed=99)
    report = evaluate(FastMLP.from_module(r1.module), TransitionDataset.from_arrays(t, q, dq, u))
    assert report["samples"] == 799 and len(report["rollout7_rmse_q"]) == 4
    for key in ("rollout7_rmse_q", "rollout7_rmse_dq"):
        for base in ("zero_change", "constant_velocity"):
            assert np.all(np.array(report[key]) < np.array(report["baselines"][base][key])), (key, base)


def test_train_and_eval_commands(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from reach_nnmpc.cli import main

    t, q, dq, u = synthetic(900)
    bag = write_bag(tmp_path / "train_bag", t, q, dq, u)
    t2, q2, dq2, u2 = synthetic(300, seed=5)
    test_bag = write_bag(tmp_path / "test_bag", t2, q2, dq2, u2)
    model = tmp_path / "model.npz"
    assert main(["train", str(bag), "--out", str(model), "--epochs", "3", "--no-progress", "--threads", "1"]) == 0
    md = load_model(model).metadata
    assert md["training_data"]["fingerprint"].startswith("sha256:") and md["metrics"]["epochs_run"] == 3
    capsys.readouterr()
    plot = tmp_path / "eval.png"
    assert main(["eval", "--model", str(model), "--data", str(test_bag), "--json", "--plot", str(plot)]) == 0
    report = json.loads(capsys.readouterr().out)
    for key in ("one_step_rmse_q", "one_step_rmse_dq", "rollout7_rmse_q", "rollout7_rmse_dq"):
        assert len(report[key]) == 4
        for base in ("zero_change", "constant_velocity"):
            assert len(report["baselines"][base][key]) == 4
    assert report["samples"] == 299
    assert plot.stat().st_size > 1000
    assert main(["eval", "--model", str(tmp_path / "nope.npz"), "--data", str(test_bag)]) == 2


def test_command_alignment_follows_the_drivers_command_sync(tmp_path: Path) -> None:
    # In command_sync "cycle" the command for t_k -> t_k+1 is sent (and logged) just before state k is read; in
    # "immediate" it is sent after state k. The same bag bytes pair differently, so the bag must say which.
    t = np.arange(40) * DT
    q = np.zeros((40, 4))
    u = np.arange(40, dtype=float)[:, None].repeat(4, axis=1)  # command k is worth k
    cycle = write_bag(tmp_path / "cycle", t, q, q, u, command_delay=-0.01, command_sync="cycle")
    ds = TransitionDataset.from_bags([cycle])
    assert np.allclose(ds.u[:, 0], np.arange(len(ds)))  # pair k got command k (logged 10 ms before state k)
    immediate = write_bag(tmp_path / "immediate", t, q, q, u, command_delay=0.02, command_sync="immediate")
    ds = TransitionDataset.from_bags([immediate])
    assert np.allclose(ds.u[:, 0], np.arange(len(ds)))  # pair k got command k (logged 20 ms after state k)


def test_packaged_default_model_loads() -> None:
    path = Path(__file__).resolve().parents[1] / "reach_nnmpc" / "data" / "default_model.npz"
    assert path.exists(), "the package must ship its default model (tools/make_default_model.sh)"
    assert packaged_model_path() == path  # what nnmpc_node loads for an empty model_path
    mf = load_model(path, expect_joints=CONTROLLED_JOINTS, expect_dt=DT)
    assert mf.fast.hidden == (25, 25) and mf.fast.activation == "relu"
    assert mf.metadata["training_data"]["fingerprint"].startswith("sha256:")
    x = np.r_[1.5, 1.5, 1.5, 1.5, np.zeros(4)]
    assert np.all(np.isfinite(mf.fast.step(x, np.zeros(4))))
