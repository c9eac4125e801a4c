"""The arm's URDF: ``urdf/alpha5.urdf.xacro`` expanded with its arguments (``prefix``, ``parent_link``, ``mount``).

ROS-free (xacro is a plain Python package). The file is found in the source tree, or where the package installs it
(``share/reach_nnmpc/urdf`` under an ``$AMENT_PREFIX_PATH`` entry or ``sys.prefix``).
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

from reach_nnmpc.kinematics import MOUNTS

XACRO_FILE = "alpha5.urdf.xacro"
_NAME = re.compile(r"^[A-Za-z0-9_/]*$")


class DescriptionError(ValueError):
    """A bad description argument or an xacro file that does not expand; the message says which."""


def xacro_path() -> Path:
    """Where ``alpha5.urdf.xacro`` is: the source tree first, then the installed share directories."""
    candidates = [Path(__file__).resolve().parents[1] / "urdf"]
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p] + [sys.prefix]
    candidates += [Path(p) / "share" / "reach_nnmpc" / "urdf" for p in prefixes]
    for folder in candidates:
        if (folder / XACRO_FILE).is_file():
            return folder / XACRO_FILE
    raise DescriptionError(f"{XACRO_FILE} not found in {[str(c) for c in candidates]}")


def robot_description(prefix: str = "", parent_link: str = "world", mount: str = "upright",
                      path: Path | str | None = None) -> str:
    """The URDF text of the arm with these xacro arguments."""
    if not _NAME.match(prefix):
        raise DescriptionError(f"prefix {prefix!r} may hold only letters, digits, '_' and '/'")
    if not parent_link or not _NAME.match(parent_link):
        raise DescriptionError(f"parent_link {parent_link!r} must be a non-empty link name")
    if mount not in MOUNTS:
        raise DescriptionError(f"mount must be one of {list(MOUNTS)}, got {mount!r}")
    if parent_link == f"{prefix}base_link":
        raise DescriptionError(f"parent_link {parent_link!r} is the arm's own base link")
    source = Path(path) if path is not None else xacro_path()
    if not source.is_file():
        raise DescriptionError(f"xacro file {source} does not exist")
    import xacro

    try:
        document = xacro.process_file(str(source), mappings={"prefix": prefix, "parent_link": parent_link,
                                                             "mount": mount})
    except Exception as exc:  # xacro raises its own XacroException, xml errors, NameError from expressions
        raise DescriptionError(f"{source}: {type(exc).__name__}: {exc}") from None
    return str(document.toprettyxml(indent="  "))
