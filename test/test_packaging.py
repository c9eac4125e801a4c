"""colcon builds the package the way the vehicle does, and the installed executables start."""

from __future__ import annotations

import configparser
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXECUTABLES = ("driver_node", "nnmpc_node", "logger_node", "description_node", "reach-nnmpc")


def test_setup_cfg_lists_existing_data_files() -> None:
    config = configparser.ConfigParser()
    config.read(ROOT / "setup.cfg")
    for target, files in config["options.data_files"].items():
        for name in filter(None, (f.strip() for f in files.replace("\n", ",").split(","))):
            assert (ROOT / name).is_file(), f"setup.cfg installs {name} into {target}, but it does not exist"


def test_package_xml_is_format_3_ament_python() -> None:
    import xml.etree.ElementTree as ET

    root = ET.parse(ROOT / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == "reach_nnmpc"
    assert root.findtext("export/build_type") == "ament_python"
    depends = {e.text for e in root.findall("exec_depend")}
    assert {"rclpy", "sensor_msgs", "std_msgs", "diagnostic_msgs", "trajectory_msgs"} <= depends


@pytest.mark.slow
def test_colcon_build_installs_runnable_executables(tmp_path: Path) -> None:
    colcon = shutil.which("colcon") or str(Path(sys.executable).with_name("colcon"))
    if not Path(colcon).exists():
        pytest.fail("colcon is not installed (requirements/test.txt: colcon-common-extensions)")
    workspace = tmp_path / "ws"
    (workspace / "src").mkdir(parents=True)
    # A copy, as on the vehicle: the workspace must not depend on the editable install of the checkout.
    shutil.copytree(
        ROOT,
        workspace / "src" / "reach_nnmpc",
        ignore=shutil.ignore_patterns(".venv", ".git", "build", "install", "log", "__pycache__", "*.egg-info", "out"),
    )
    result = subprocess.run(
        [colcon, "build", "--packages-select", "reach_nnmpc"],
        cwd=workspace,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    prefix = workspace / "install" / "reach_nnmpc"
    for exe in EXECUTABLES:
        assert (prefix / "lib" / "reach_nnmpc" / exe).is_file(), f"{exe} not installed under lib/reach_nnmpc"
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "reach_nnmpc").is_file()
    assert (prefix / "share" / "reach_nnmpc" / "package.xml").is_file()
    assert (prefix / "share" / "reach_nnmpc" / "launch" / "reach_nnmpc.launch.py").is_file()

    # The installed driver_node starts, keeps retrying a missing port instead of crashing, and stops on SIGINT.
    site = next((prefix / "lib").glob("python3*/site-packages"))
    env = dict(os.environ, PYTHONPATH=f"{site}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    proc = subprocess.Popen(
        [str(prefix / "lib" / "reach_nnmpc" / "driver_node"), "--ros-args", "-p", "port:=/dev/reach_nnmpc_missing"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines: list[str] = []
    assert proc.stdout is not None

    def read_output() -> None:  # a thread: a hung process cannot hang the test
        for line in proc.stdout or ():
            lines.append(line)

    reader = threading.Thread(target=read_output, daemon=True)
    reader.start()
    try:
        # A cold start on a busy machine can take long: wait for the node to say it runs, not for a fixed time.
        deadline = time.monotonic() + 60.0
        while not any("driving" in line for line in lines) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert any("driving" in line for line in lines), "".join(lines)[-2000:]
        time.sleep(2.5)  # retries of the missing port (one a second): it keeps running, it does not crash
        assert proc.poll() is None, f"driver_node exited early: {''.join(lines)[-2000:]}"
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            reader.join(timeout=5.0)
    assert proc.returncode == 0, "".join(lines)[-2000:]
    # The installed package finds its arm description in the install's share directory (as on the vehicle).
    found = subprocess.run(
        [sys.executable, "-c", "from reach_nnmpc.description import xacro_path; print(xacro_path())"],
        env=dict(env, AMENT_PREFIX_PATH=str(prefix)), cwd=tmp_path, capture_output=True, text=True,
    )
    assert found.stdout.strip() == str(prefix / "share" / "reach_nnmpc" / "urdf" / "alpha5.urdf.xacro"), found
    assert str(site) in subprocess.run(
        [sys.executable, "-c", "import reach_nnmpc, sys; print(reach_nnmpc.__file__)"],
        env=env,
        cwd=tmp_path,  # not the checkout: `python -c` puts the working directory first on sys.path
        capture_output=True,
        text=True,
    ).stdout
