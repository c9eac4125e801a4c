"""Inference cost of the delta-state MLP: torch eager (no_grad) against the numpy fast path, single and batched.

    .venv/bin/python bench/bench_inference.py [--model MODEL] [--calls 3000] [--threads 1]

Per call: median and p10/p90 in µs. Rows: one step (x (8,), u (4,)) and a batch of K=256 states, for torch eager
(tensors in, no conversion; and with numpy↔tensor conversion, what a numpy caller pays), the FastMLP, the FastMLP's
step_jacobian, and torch.autograd.functional.jacobian for comparison. Results also go to bench/results/inference.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from reach_nnmpc.model.fast import FastMLP
from reach_nnmpc.model.mlp import DeltaStateMLP
from reach_nnmpc.model.modelfile import load_model

RESULTS = Path(__file__).resolve().parent / "results" / "inference.json"


def measure(fn: Callable[[], object], calls: int, warmup: int = 50) -> dict[str, float]:
    for _ in range(warmup):
        fn()
    samples = np.empty(calls)
    clock = time.perf_counter_ns
    for i in range(calls):
        t0 = clock()
        fn()
        samples[i] = clock() - t0
    us = samples / 1000.0
    return {"median_us": float(np.median(us)), "p10_us": float(np.percentile(us, 10)),
            "p90_us": float(np.percentile(us, 90)), "calls": calls}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--model", help="model file (default: a randomly initialised paper-sized net)")
    parser.add_argument("--calls", type=int, default=3000)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.model:
        mf = load_model(args.model)
        module, fast = mf.module, mf.fast
    else:
        torch.manual_seed(0)
        module = DeltaStateMLP()
        fast = FastMLP.from_module(module)
    module.eval()
    rng = np.random.default_rng(0)
    k = args.batch
    x1, u1 = rng.normal(size=8), rng.normal(size=4)
    xk, uk = rng.normal(size=(k, 8)), rng.normal(size=(k, 4))
    tx1, tu1 = torch.from_numpy(x1), torch.from_numpy(u1)
    txk, tuk = torch.from_numpy(xk), torch.from_numpy(uk)

    def torch_single() -> object:
        with torch.no_grad():
            return module.step(tx1, tu1)

    def torch_single_np() -> object:
        with torch.no_grad():
            return module.step(torch.from_numpy(x1), torch.from_numpy(u1)).numpy()

    def torch_batch() -> object:
        with torch.no_grad():
            return module.step(txk, tuk)

    def torch_batch_np() -> object:
        with torch.no_grad():
            return module.step(torch.from_numpy(xk), torch.from_numpy(uk)).numpy()

    def autograd_jac() -> object:
        return torch.autograd.functional.jacobian(module.step, (tx1, tu1))

    few = max(200, args.calls // 10)
    rows: dict[str, dict[str, float]] = {
        "torch_eager_single": measure(torch_single, args.calls),
        "torch_eager_single_numpy_io": measure(torch_single_np, args.calls),
        "fast_single": measure(lambda: fast.step(x1, u1), args.calls),
        f"torch_eager_batch{k}": measure(torch_batch, few),
        f"torch_eager_batch{k}_numpy_io": measure(torch_batch_np, few),
        f"fast_batch{k}": measure(lambda: fast.step(xk, uk), few),
        "fast_step_jacobian_single": measure(lambda: fast.step_jacobian(x1, u1), args.calls),
        f"fast_step_jacobian_batch{k}": measure(lambda: fast.step_jacobian(xk, uk), few),
        "torch_autograd_jacobian_single": measure(autograd_jac, few),
        "fast_rollout7_single": measure(lambda: fast.rollout(x1, np.tile(u1, (7, 1))), args.calls),
    }
    result: dict[str, Any] = {
        "model": args.model or "random init, 12-25-25-8 relu",
        "threads": args.threads,
        "batch": k,
        "machine": {"python": platform.python_version(), "numpy": np.__version__, "torch": torch.__version__,
                    "processor": platform.processor() or platform.machine()},
        "results": rows,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1) + "\n")
    width = max(len(r) for r in rows)
    print(f"{'call':<{width}}  {'median µs':>10}  {'p10':>9}  {'p90':>9}")
    for name, r in rows.items():
        print(f"{name:<{width}}  {r['median_us']:>10.1f}  {r['p10_us']:>9.1f}  {r['p90_us']:>9.1f}")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
