"""``reach-nnmpc demo``: the whole stack, end to end, on the simulated arm.

What runs, each in its own process, exactly as on the vehicle:

    reach-nnmpc sim serve  (MuJoCo arm + payload behind a pty speaking BPL)
    driver_node            (serial ⇄ /joint_states, effort_controller/commands; raw serial captured)
    nnmpc_node             (or the PID baseline with --controller pid)
    logger_node            (every topic into a rosbag2 MCAP bag)
    description_node       (/robot_description, so the bag shows the arm in Foxglove)

A reference step is applied from the start pose; when ``--duration`` seconds have passed since the first command,
everything is stopped, the bag is read back and the step response is summarised (settling, overshoot, RMSE, solve
times) and plotted.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from reach_nnmpc.cli import CommandError
from reach_nnmpc.commands.demo_report import DemoReport, analyse_bag, plot_report
from reach_nnmpc.mpc.cases import PAPER_CASES
from reach_nnmpc.mpc.config import SAME_CYCLE_DELAY_FRACTION, SOLVERS, MPCConfig
from reach_nnmpc.sim.payloads import load_payload


def register(subparsers: Any, name: str) -> None:
    parser = subparsers.add_parser(name, help="closed loop on the simulated arm: emulator, driver, NNMPC, logger")
    parser.add_argument("--payload", default="wrench", help="none, wrench, weights or a payload YAML (unknown to "
                        "the controller)")
    parser.add_argument("--start", type=float, nargs=4, metavar="Q", help="start pose [rad] (default: the case's)")
    parser.add_argument("--target", type=float, nargs=4, metavar="Q", help="reference [rad] (default: the case's)")
    parser.add_argument("--duration", type=float, default=6.0, help="seconds after the first command")
    parser.add_argument("--controller", choices=("nnmpc", "pid"), default="nnmpc")
    parser.add_argument("--solver", default=MPCConfig().solver, choices=SOLVERS,
                        help=f"NNMPC solver (default: {MPCConfig().solver})")
    parser.add_argument("--adaptation", choices=("on", "off"), default="off",
                        help="online MPC weight adaptation (off by default: no consistent benefit measured yet)")
    parser.add_argument("--model", help="model file (default: the packaged default model of the --mount)")
    parser.add_argument("--seed", type=int, default=0, help="simulator randomisation seed (0 = nominal physics)")
    parser.add_argument("--mount", choices=("upright", "inverted"), default="upright",
                        help="how the simulated arm is mounted (inverted = base roll π; docs/physics.md §6.1)")
    parser.add_argument("--base-motion", default="none", metavar="SPEC",
                        help="vehicle motion under the arm: none, random (from --seed), random:N, or "
                             "roll=DEG@HZ,pitch=DEG@HZ,heave=M@HZ (docs/physics.md §6.2)")
    parser.add_argument("--out", type=Path, help="output directory (default: out/demo_<time>)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--controller-param", action="append", default=[], metavar="NAME:=VALUE",
                        help="extra nnmpc_node parameter, e.g. 'r:=[0.4, 1.0, 3.0, 23.0]' (repeatable)")
    parser.add_argument("--driver-param", action="append", default=[], metavar="NAME:=VALUE",
                        help="extra driver_node parameter, e.g. 'command_sync:=immediate' (repeatable)")
    parser.add_argument("--command-sync", choices=("same", "cycle"), default="same",
                        help="same (default): the command goes out in the same cycle once the solve is done "
                             "(driver command_sync: immediate, controller delay_steps 0, delay_fraction = the "
                             "measured lag); cycle: at the next cycle (command_sync: cycle, delay_steps 1, "
                             "delay_fraction 0)")
    parser.add_argument("--garbage", type=float, default=0.0, help="serial fault: probability of garbage per reply")
    parser.add_argument("--corrupt", type=float, default=0.0, help="serial fault: probability of a broken CRC")
    parser.set_defaults(func=run)


@dataclass
class _Process:
    name: str
    popen: subprocess.Popen[bytes]
    log: IO[bytes]


class _Stack:
    """The child processes, started in order and always stopped in reverse, logs in ``out/logs``."""

    def __init__(self, out: Path, env: dict[str, str]) -> None:
        self.out = out
        self.env = env
        self.processes: list[_Process] = []
        (out / "logs").mkdir(parents=True, exist_ok=True)

    def start(self, name: str, argv: list[str]) -> subprocess.Popen[bytes]:
        log = (self.out / "logs" / f"{name}.log").open("wb")
        try:
            popen = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=self.env,
                                     start_new_session=True)
        except OSError:
            log.close()
            raise
        self.processes.append(_Process(name, popen, log))
        return popen

    def check_alive(self) -> None:
        for proc in self.processes:
            code = proc.popen.poll()
            if code is not None:
                log = self.out / "logs" / f"{proc.name}.log"
                lines = [line.strip() for line in log.read_text(errors="replace").splitlines() if line.strip()]
                last = f" ({lines[-1][:200]})" if lines else ""
                raise CommandError(f"{proc.name} exited with code {code}{last}; its log: {log}")

    def stop(self, name: str, sig: int = signal.SIGINT, timeout: float = 15.0) -> int | None:
        """Signal one process and wait; kill it (its whole session) if it does not stop."""
        for proc in self.processes:
            if proc.name == name and proc.popen.poll() is None:
                proc.popen.send_signal(sig)
                try:
                    return proc.popen.wait(timeout)
                except subprocess.TimeoutExpired:
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(proc.popen.pid, signal.SIGKILL)
                    with contextlib.suppress(subprocess.TimeoutExpired):
                        return proc.popen.wait(5)
        return None

    def stop_all(self) -> None:
        """Every process stopped and every log closed, whatever one of them does."""
        for proc in reversed(self.processes):
            try:
                self.stop(proc.name)
            finally:
                proc.log.close()


def _ros_list(values: Any) -> str:
    return "[" + ", ".join(f"{float(v):.6f}" for v in values) + "]"


def _node(module: str) -> list[str]:
    return [sys.executable, "-m", f"reach_nnmpc.nodes.{module}"]


def run(args: argparse.Namespace) -> int:
    payload_key = args.payload if args.payload in PAPER_CASES else "none"
    start = tuple(args.start or PAPER_CASES[payload_key][0])
    target = tuple(args.target or PAPER_CASES[payload_key][1])
    if not args.duration > 0:
        raise ValueError("--duration must be positive")
    from reach_nnmpc.sim.base_motion import parse_base_motion

    motion = parse_base_motion(args.base_motion, args.seed)  # a bad spec fails here, before anything starts
    motion_text = "fixed base" if motion is None else motion.describe()
    out: Path = args.out or Path("out") / time.strftime("demo_%Y%m%d_%H%M%S")
    # Everything the children would trip over is checked here first, before anything is started or written.
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ValueError(f"--out {out}: exists and is not empty (an earlier run's?); give a new folder")
    load_payload(args.payload)  # ValueError naming the payload and what is wrong with it
    if args.model:
        from reach_nnmpc.model.modelfile import load_model

        load_model(args.model)  # ModelFileError (a ValueError): missing, truncated, not a model
    sync_driver, sync_controller = _sync_params(args.command_sync)
    driver_args = sync_driver + _params(args.driver_param, "--driver-param")  # ValueError for an entry without ':='
    controller_args = list(sync_controller)
    controller_extra = _params(args.controller_param, "--controller-param")
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    # Fast DDS's default shared-memory transport loses most messages between processes on these machines.
    env.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "UDPv4")
    env.setdefault("ROS_DOMAIN_ID", str(random.randint(120, 220)))
    port = out / "ttyALPHA5"
    bag = out / "bag"
    stack = _Stack(out, env)
    progress = sys.stderr
    try:
        stack.start(
            "sim",
            [sys.executable, "-m", "reach_nnmpc.cli", "sim", "serve", "--plant", "mujoco", "--payload", args.payload,
             "--seed", str(args.seed), "--link", str(port), "--start", *map(str, start),
             "--mount", args.mount, "--base-motion", args.base_motion,
             "--garbage", str(args.garbage), "--corrupt", str(args.corrupt)],
        )
        _wait_for(lambda: port.exists(), 60.0, stack, "the emulator's device path")
        print(f"[demo] simulated arm on {port} (payload: {args.payload}, mount: {args.mount}, {motion_text})",
              file=progress)
        # Discovery every 0.1 s: the controller starts commanding on its first state, and a topic is recorded only
        # from the moment the logger has found it.
        stack.start("logger", [*_node("logger_node"), "--ros-args", "-p", f"output_dir:={bag}",
                               "-p", "discovery_period_s:=0.1"])
        stack.start("description", [*_node("description_node")])  # /robot_description, latched
        stack.start("driver", [*_node("driver_node"), "--ros-args", "-p", f"port:={port}",
                               "-p", "capture_serial:=true", *driver_args])
        controller_args += ["-p", f"reference:={_ros_list(target)}", "-p", f"controller:={args.controller}",
                            "-p", f"solver:={args.solver}", "-p", f"adaptation:={args.adaptation == 'on'}"]
        controller_args += ["-p", f"mount:={args.mount}"]  # the packaged model of that mount, the PID's feed-forward
        if args.model:
            controller_args += ["-p", f"model_path:={Path(args.model).resolve()}"]
        controller_args += controller_extra
        time.sleep(2.0)  # let the logger discover the driver's topics before the step begins
        stack.check_alive()
        stack.start("controller", [*_node("nnmpc_node"), "--ros-args", *controller_args])
        sync = " ".join(p for p in sync_driver + sync_controller if p != "-p")
        print(f"[demo] {args.controller} controller: step {start} -> {target}, {args.duration} s; command sync "
              f"{args.command_sync} ({sync})", file=progress)
        first_command = _wait_for_first_command(stack, out)
        while time.monotonic() - first_command < args.duration:
            stack.check_alive()
            time.sleep(0.2)
    finally:
        try:
            stack.stop("controller")
            time.sleep(0.5)  # the driver's watchdog puts the arm in position hold; the logger records it
            stack.stop("driver")
            stack.stop("logger", signal.SIGTERM)
        finally:
            stack.stop_all()
    report = analyse_bag(bag, target=target, duration=args.duration, controller=args.controller,
                         payload=args.payload)
    plot_path = plot_report(report, out / "step_response.png")
    summary = report.summary()
    summary.update({"bag": str(bag), "plot": str(plot_path), "mount": args.mount,
                    "base_motion": None if motion is None else motion.as_dict()})
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"mount {args.mount}, {motion_text}")
        _print_summary(report, summary)
    return 0


def _params(extras: list[str], option: str) -> list[str]:
    """``-p NAME:=VALUE`` arguments; ValueError for an entry without ``:=``."""
    out: list[str] = []
    for extra in extras:
        if ":=" not in extra:
            raise ValueError(f"{option} takes NAME:=VALUE, got {extra!r}")
        out += ["-p", extra]
    return out


def _sync_params(mode: str) -> tuple[list[str], list[str]]:
    """(driver, controller) parameters of a ``--command-sync`` mode (later ``--*-param`` entries override them)."""
    if mode == "cycle":
        return ["-p", "command_sync:=cycle"], ["-p", "delay_steps:=1", "-p", "delay_fraction:=0.0"]
    return (["-p", "command_sync:=immediate"],
            ["-p", "delay_steps:=0", "-p", f"delay_fraction:={SAME_CYCLE_DELAY_FRACTION!r}"])


def _wait_for(condition: Any, timeout: float, stack: _Stack, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        stack.check_alive()
        if time.monotonic() > deadline:
            raise CommandError(f"timed out after {timeout} s waiting for {what}; logs: {stack.out / 'logs'}")
        time.sleep(0.1)


def _wait_for_first_command(stack: _Stack, out: Path, timeout: float = 60.0) -> float:
    """Wall time at which the controller's first command reached the arm (the driver logs it once)."""
    log = out / "logs" / "driver.log"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        stack.check_alive()
        if log.exists() and b"first effort command" in log.read_bytes():
            return time.monotonic()
        time.sleep(0.05)
    raise CommandError(f"the controller sent no command within {timeout} s; see {log}")


def _print_summary(report: DemoReport, summary: dict[str, Any]) -> None:
    print(f"controller {report.controller}, payload {report.payload}, {report.samples} states")
    print(f"{'joint':<8}{'rise s':>9}{'settle s':>10}{'overshoot %':>13}{'ss err rad':>12}{'rmse rad':>10}")
    m = report.metrics
    for j, name in enumerate(report.joints):
        rise = "-" if m.rise_time_s[j] is None else f"{m.rise_time_s[j]:.2f}"
        settle = "never" if m.settling_time_s[j] is None else f"{m.settling_time_s[j]:.2f}"
        print(f"{name:<8}{rise:>9}{settle:>10}{m.overshoot_pct[j]:>13.1f}{m.steady_state_error[j]:>12.4f}"
              f"{m.rmse[j]:>10.4f}")
    if summary.get("solve_ms_p50") is not None:
        print(f"solve time p50 {summary['solve_ms_p50']:.1f} ms, p99 {summary['solve_ms_p99']:.1f} ms, "
              f"max {summary['solve_ms_max']:.1f} ms; fallbacks {summary['fallbacks']}")
    print(f"bag:  {summary['bag']}")
    print(f"plot: {summary['plot']}")
