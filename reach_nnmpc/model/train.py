"""Training of the delta-state MLP: MSE on normalised targets, Adam (lr 0.001), early stopping, deterministic.

Determinism: ``torch.manual_seed(seed)`` (initial weights), a seeded ``torch.Generator`` for the mini-batch order,
``torch.use_deterministic_algorithms(True)`` and a fixed thread count; the same data, seed and thread count give
bit-identical weights.
"""

from __future__ import annotations

import copy
import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from reach_nnmpc.model.dataset import TransitionDataset
from reach_nnmpc.model.evaluate import evaluate
from reach_nnmpc.model.fast import FastMLP
from reach_nnmpc.model.mlp import DeltaStateMLP
from reach_nnmpc.model.modelfile import save_model


@dataclass
class TrainConfig:
    epochs: int = 400
    batch_size: int = 128
    lr: float = 1e-3
    seed: int = 0
    patience: int = 30  # epochs without a validation improvement before stopping
    min_delta: float = 0.0  # relative improvement that counts
    hidden: tuple[int, ...] = (25, 25)
    activation: str = "relu"
    threads: int = 1  # a 25-wide net gains nothing from more; on shared cores 2 threads can be much slower
    n_blocks: int = 10
    val_every: int = 5
    guard: int = 10
    progress: bool = True


@dataclass
class TrainResult:
    module: DeltaStateMLP
    metrics: dict[str, Any]
    history: list[dict[str, float]] = field(default_factory=list)
    train_index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    val_index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


def set_determinism(seed: int, threads: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed % (2**32))  # nothing here draws from it; for user code
    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(max(1, threads))


def train_model(dataset: TransitionDataset, config: TrainConfig | None = None) -> TrainResult:
    """Train on the time-block split of ``dataset``; returns the best-validation module and its metrics."""
    cfg = config or TrainConfig()
    set_determinism(cfg.seed, cfg.threads)
    train_idx, val_idx = dataset.split(cfg.n_blocks, cfg.val_every, cfg.guard)
    if len(train_idx) < 10 or len(val_idx) < 2:
        raise ValueError(f"too little data to train: {len(train_idx)} training / {len(val_idx)} validation samples "
                         f"from {len(dataset)}")
    inputs = torch.from_numpy(dataset.inputs)
    targets = torch.from_numpy(dataset.target)
    module = DeltaStateMLP(dataset.n_joints, cfg.hidden, cfg.activation, dataset.joint_names, dataset.dt)
    module.fit_normalisation(inputs[train_idx], targets[train_idx])
    with torch.no_grad():
        y_norm = module.normalise_targets(targets)
    x_tr, y_tr = inputs[train_idx], y_norm[train_idx]
    x_va, y_va = inputs[val_idx], y_norm[val_idx]
    optimiser = torch.optim.Adam(module.parameters(), lr=cfg.lr)
    loss_fn = torch.nn.MSELoss()
    gen = torch.Generator().manual_seed(cfg.seed)
    n_train = len(train_idx)
    best_val = float("inf")
    best_state = copy.deepcopy(module.state_dict())
    best_epoch = 0
    history: list[dict[str, float]] = []
    start = time.perf_counter()
    bar: Any = None
    if cfg.progress:
        from tqdm import tqdm

        bar = tqdm(total=cfg.epochs, desc="train", unit="epoch", dynamic_ncols=True)
    epoch = 0
    try:
        for epoch in range(1, cfg.epochs + 1):
            module.train()
            perm = torch.randperm(n_train, generator=gen)
            total = 0.0
            for b in range(0, n_train, cfg.batch_size):
                sel = perm[b:b + cfg.batch_size]
                optimiser.zero_grad(set_to_none=True)
                loss = loss_fn(module.forward_normalised(x_tr[sel]), y_tr[sel])
                loss.backward()
                optimiser.step()
                total += loss.item() * len(sel)
            module.eval()
            with torch.no_grad():
                val_loss = float(loss_fn(module.forward_normalised(x_va), y_va))
            train_loss = total / n_train
            history.append({"epoch": epoch, "train_loss": train_loss, "val_loss": val_loss})
            if val_loss < best_val * (1.0 - cfg.min_delta):
                best_val, best_epoch = val_loss, epoch
                best_state = copy.deepcopy(module.state_dict())
            if bar is not None:
                bar.set_postfix(train=f"{train_loss:.3e}", val=f"{val_loss:.3e}", best=best_epoch)
                bar.update(1)
            if epoch - best_epoch >= cfg.patience:
                break
    finally:
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - start
    module.load_state_dict(best_state)
    module.eval()
    fast = FastMLP.from_module(module)
    val_eval = evaluate(fast, dataset.subset(val_idx))
    metrics: dict[str, Any] = {
        "train_loss": history[best_epoch - 1]["train_loss"] if best_epoch else None,
        "val_loss": best_val,
        "best_epoch": best_epoch,
        "epochs_run": epoch,
        "stopped_early": epoch < cfg.epochs,
        "train_seconds": seconds,
        "train_samples": len(train_idx),
        "val_samples": len(val_idx),
        "validation": val_eval,
    }
    return TrainResult(module, metrics, history, train_idx, val_idx)


def train_from_bags(bags: Sequence[str | os.PathLike[str]], out: str | os.PathLike[str],
                    config: TrainConfig | None = None) -> TrainResult:
    """Dataset from ``bags``, train, save the model file (with fingerprint, config and metrics) to ``out``."""
    cfg = config or TrainConfig()
    dataset = TransitionDataset.from_bags(bags)
    result = train_model(dataset, cfg)
    training = asdict(cfg)
    training.pop("progress")
    training["optimizer"] = "Adam"
    training["loss"] = "MSE on normalised targets (tanh space)"
    training["torch_version"] = torch.__version__
    save_model(out, result.module, data_fingerprint=dataset.fingerprint(),
               data_sources=[Path(b).name for b in bags],
               samples={"total": len(dataset), "train": result.metrics["train_samples"],
                        "validation": result.metrics["val_samples"]},
               metrics=result.metrics, training=training,
               extra={"dataset": dataset.info})
    return result
