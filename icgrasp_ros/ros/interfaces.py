"""The optional ``icgrasp_msgs`` interfaces (``Grasp.msg``, ``PlanGrasps.srv``).

They are a CMake package that ``scripts/build_interfaces.sh`` builds with colcon into
``install/icgrasp_msgs`` of the checkout (``interfaces/icgrasp_msgs``). Where the package is
importable as it is (a sourced ROS workspace) it is used; else it is loaded from
``$ICGRASP_MSGS_PREFIX`` or the checkout's install: its type support libraries are loaded first
by absolute path, since rclpy's dispatcher opens them by bare name, which only
``LD_LIBRARY_PATH`` set before Python started would find. Without them the planner works on
its topics alone (``load`` says why).
"""

from __future__ import annotations

import ctypes
import importlib
import os
import sys
from functools import lru_cache
from pathlib import Path
from types import ModuleType

PACKAGE = "icgrasp_msgs"
PREFIX_ENV = "ICGRASP_MSGS_PREFIX"
CHECKOUT_PREFIX = Path(__file__).resolve().parents[2] / "install" / PACKAGE
# the generated libraries, each after those it links against
_LIBRARIES = (
    "rosidl_generator_c",
    "rosidl_typesupport_c",
    "rosidl_typesupport_cpp",
    "rosidl_typesupport_fastrtps_c",
    "rosidl_typesupport_fastrtps_cpp",
    "rosidl_typesupport_introspection_c",
    "rosidl_typesupport_introspection_cpp",
    "rosidl_generator_py",
)


def prefix() -> Path:
    """Where the built package is looked for: ``$ICGRASP_MSGS_PREFIX`` or the checkout's."""
    return Path(os.environ.get(PREFIX_ENV) or CHECKOUT_PREFIX)


def _from_prefix(root: Path) -> None:
    """Make the package at ``root`` importable: its libraries loaded, its Python on the path."""
    for name in _LIBRARIES:
        ctypes.CDLL(str(root / "lib" / f"lib{PACKAGE}__{name}.so"), mode=ctypes.RTLD_GLOBAL)
    version = f"python{sys.version_info.major}.{sys.version_info.minor}"
    sys.path.insert(0, str(root / "lib" / version / "site-packages"))


@lru_cache(maxsize=1)
def load() -> tuple[ModuleType, ModuleType] | str:
    """(``icgrasp_msgs.msg``, ``icgrasp_msgs.srv``), or why they cannot be had."""
    try:
        return _modules()
    except Exception:  # noqa: BLE001 - not importable as it is: try the built install
        pass
    root = prefix()
    if not (root / "lib").is_dir():
        return (
            f"{PACKAGE} is not built (no {root}; run scripts/build_interfaces.sh, or set "
            f"{PREFIX_ENV})"
        )
    try:
        _from_prefix(root)
        return _modules()
    except Exception as err:  # noqa: BLE001 - a broken build is a reason, not a crash
        return f"{PACKAGE} at {root} does not load: {err}"


def _modules() -> tuple[ModuleType, ModuleType]:
    msg = importlib.import_module(f"{PACKAGE}.msg")
    srv = importlib.import_module(f"{PACKAGE}.srv")
    # rosidl's UnsupportedTypeSupport where the type support libraries cannot be opened
    type(srv.PlanGrasps).__import_type_support__()
    return msg, srv
