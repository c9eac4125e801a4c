"""Keeps requirements/lock.txt honest (stdlib only: it runs before and outside the project's venv).

    python tools/check_lock.py --stamp          write the requirement files' digest into the lock (tools/lock.sh)
    python tools/check_lock.py                  fail if the requirement files changed since the lock was made
    python tools/check_lock.py --venv .venv     also fail unless that venv holds exactly the locked packages

The digest covers requirements/{build,ros,runtime,test}.txt byte for byte, so any edit to them (a new package, a
changed pin, a comment) asks for `tools/lock.sh`. Installed-versus-locked: every locked package must be installed at
its locked version, and every other installed distribution must be either the installer (pip) or metadata shipped
inside a locked wheel (the ROS wheels carry egg-info directories of their own, e.g. rclpy-7.1.5-py3.11.egg-info
inside ros-rclpy, which `pip freeze` lists as if they were packages).
"""

from __future__ import annotations

import argparse
import hashlib
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
INPUTS = tuple(ROOT / "requirements" / f"{name}.txt" for name in ("build", "ros", "runtime", "test"))
LOCK = ROOT / "requirements" / "lock.txt"
STAMP_PREFIX = "# requirement files sha256: "
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s\\;]+)")


def canonical(name: str) -> str:
    """PEP 503 normalised project name."""
    return re.sub(r"[-_.]+", "-", name).lower()


def inputs_digest() -> str:
    h = hashlib.sha256()
    for path in INPUTS:
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def locked_pins(text: str) -> dict[str, str]:
    return {canonical(m.group(1)): m.group(2) for line in text.splitlines() if (m := _PIN.match(line))}


def recorded_digest(text: str) -> str | None:
    for line in text.splitlines():
        if line.startswith(STAMP_PREFIX):
            return line[len(STAMP_PREFIX):].strip()
    return None


def write_stamp() -> None:
    lines = [line for line in LOCK.read_text().splitlines() if not line.startswith(STAMP_PREFIX)]
    # after pip-compile's header block (the leading comment lines)
    at = next((i for i, line in enumerate(lines) if not line.startswith("#")), len(lines))
    lines.insert(at, STAMP_PREFIX + inputs_digest())
    LOCK.write_text("\n".join(lines) + "\n")


def check_inputs(text: str) -> list[str]:
    recorded = recorded_digest(text)
    if recorded is None:
        return [f"{LOCK.relative_to(ROOT)} has no '{STAMP_PREFIX.strip()}' line: run tools/lock.sh"]
    if recorded != inputs_digest():
        return ["the requirement files changed since requirements/lock.txt was made: run tools/lock.sh "
                "(and commit the new lock)"]
    return []


_PROBE = r"""
import json, importlib.metadata as md
out = []
for d in md.distributions():
    files = [str(f) for f in (d.files or [])]
    out.append([d.metadata["Name"], d.version, files, str(getattr(d, "_path", ""))])
print(json.dumps(out))
"""


def check_venv(venv: Path, pins: dict[str, str]) -> list[str]:
    import json

    python = venv / "bin" / "python"
    raw = subprocess.run([str(python), "-c", _PROBE], check=True, capture_output=True, text=True).stdout
    dists = json.loads(raw)
    installed: dict[str, str] = {}
    shipped_paths: set[str] = set()
    meta_dirs: dict[str, str] = {}
    for name, version, files, path in dists:
        key = canonical(name)
        installed[key] = version
        meta_dirs[key] = Path(path).name
        if key in pins:
            shipped_paths.update(Path(f).parts[0] for f in files if f)
    problems = []
    for key, version in sorted(pins.items()):
        if key not in installed:
            problems.append(f"locked {key}=={version} is not installed")
        elif installed[key] != version:
            problems.append(f"{key} is {installed[key]}, the lock says {version}")
    project = canonical("reach_nnmpc")
    for key, version in sorted(installed.items()):
        if key in pins or key in (project, "pip"):
            continue
        if meta_dirs[key] not in shipped_paths:
            problems.append(f"{key}=={version} is installed but not in the lock")
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--stamp", action="store_true", help="write the requirement files' digest into the lock")
    parser.add_argument("--venv", type=Path, help="check that this venv holds exactly the locked packages")
    args = parser.parse_args(argv)
    if args.stamp:
        write_stamp()
        return 0
    text = LOCK.read_text()
    problems = check_inputs(text)
    if args.venv is not None:
        problems += check_venv(args.venv, locked_pins(text))
    for problem in problems:
        print(f"[check_lock] {problem}", file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
