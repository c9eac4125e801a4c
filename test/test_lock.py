"""requirements/lock.txt must describe today's requirement files, and must pin every package with hashes."""

from __future__ import annotations

import importlib.util
import re
import shutil
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _load_checker(root: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location("check_lock", root / "tools" / "check_lock.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_lock_matches_the_requirement_files() -> None:
    checker = _load_checker(ROOT)
    assert checker.check_inputs(checker.LOCK.read_text()) == []


@pytest.mark.parametrize("edit", ["append a package", "change a pin", "touch a comment"])
def test_a_requirement_change_without_a_new_lock_fails(tmp_path: Path, edit: str) -> None:
    for sub in ("tools", "requirements"):
        shutil.copytree(ROOT / sub, tmp_path / sub, ignore=shutil.ignore_patterns("__pycache__"))
    runtime = tmp_path / "requirements" / "runtime.txt"
    text = runtime.read_text()
    if edit == "append a package":
        text += "rich>=13\n"
    elif edit == "change a pin":
        text = text.replace("pyserial==3.5", "pyserial==3.4")
    else:
        text = "# reviewed\n" + text
    runtime.write_text(text)
    checker = _load_checker(tmp_path)
    problems = checker.check_inputs(checker.LOCK.read_text())
    assert problems and "tools/lock.sh" in problems[0]


def test_every_locked_package_is_pinned_exactly_with_a_hash() -> None:
    text = (ROOT / "requirements" / "lock.txt").read_text()
    entries = re.split(r"\n(?=[A-Za-z0-9])", text.split("\n", 1)[1])
    pins = [e for e in entries if re.match(r"^[A-Za-z0-9]", e)]
    assert len(pins) > 100
    for entry in pins:
        assert re.match(r"^[A-Za-z0-9][A-Za-z0-9._-]*==\S+ \\", entry), entry.splitlines()[0]
        assert "--hash=sha256:" in entry, entry.splitlines()[0]
    names = {re.split(r"==", e, maxsplit=1)[0].lower() for e in pins}
    assert {"torch", "numpy", "mujoco", "ros-jazzy-rclpy", "nlopt", "numba", "setuptools"} <= names
    assert re.search(r"^torch==2\.13\.0\+cpu ", text, re.M), "torch must stay the CPU build 2.13.0"
