"""``reach-nnmpc train BAG... --out MODEL``: fit the delta-state MLP on recorded bags and write one model file."""

from __future__ import annotations

import argparse
from typing import Any


def _hidden(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(v) for v in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"hidden sizes must be comma-separated integers, got {text!r}") from exc
    if not sizes or min(sizes) < 1:
        raise argparse.ArgumentTypeError(f"hidden sizes must be positive, got {text!r}")
    return sizes


def register(subparsers: Any, name: str) -> None:
    p = subparsers.add_parser(name, help="train the delta-state MLP on recorded bags",
                              description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("bags", nargs="+", metavar="BAG", help="bag directories or .mcap files")
    p.add_argument("--out", required=True, metavar="MODEL", help="model file to write (.npz)")
    p.add_argument("--epochs", type=int, default=400, help="maximum epochs (default 400; early stopping)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--batch-size", type=int, default=128, help="mini-batch size (default 128)")
    p.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (default 0.001, the paper's)")
    p.add_argument("--patience", type=int, default=30, help="epochs without validation improvement (default 30)")
    p.add_argument("--hidden", type=_hidden, default=(25, 25), help="hidden sizes, e.g. 25,25 (default)")
    p.add_argument("--activation", default="relu", choices=("relu", "tanh", "softplus"))
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from reach_nnmpc.model.evaluate import format_table
    from reach_nnmpc.model.train import TrainConfig, train_from_bags

    cfg = TrainConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                      patience=args.patience, hidden=tuple(args.hidden), activation=args.activation,
                      threads=args.threads, progress=not args.no_progress)
    result = train_from_bags(args.bags, args.out, cfg)
    m = result.metrics
    print(f"wrote {args.out}: {m['train_samples']} training / {m['val_samples']} validation samples, "
          f"best epoch {m['best_epoch']} of {m['epochs_run']}, val loss {m['val_loss']:.4e}, "
          f"{m['train_seconds']:.1f} s")
    print("validation split:")
    print(format_table(m["validation"]))
    return 0
