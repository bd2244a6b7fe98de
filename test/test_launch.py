"""The launch files in launch/: their arguments, the nodes they start and what reaches each node.

Each file is read two ways, and the same assertions run on both:

- ``real``: where ``launch`` and ``launch_ros`` import (a full ROS 2 install), the real launch
  description is evaluated in a ``LaunchContext``: the arguments are declared and each Node's
  substitutions are performed, as ``ros2 launch`` does before it starts the processes.
- ``stub``: everywhere (ROS 2 from PyPI wheels has no ``launch``), the file is loaded with the
  small recording stand-ins below put in place of the launch modules.

The package's share directory is a temporary ament prefix with the repository's config files.
"""

from __future__ import annotations

import importlib.util
import os
import runpy
import shutil
import sys
import types
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import pytest
import setuptools
import yaml

REPO = Path(__file__).resolve().parents[1]
LAUNCH_DIR = REPO / "launch"
PACKAGE = "icgrasp_ros"
LAUNCH_FILES = ("planner.launch.py", "sim.launch.py", "demo.launch.py")


# -- test-only stand-ins for the launch modules -------------------------------------------------
class Recorded:
    """Stand-in for a launch class: keeps the arguments it was constructed with, does nothing."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class StubLaunchDescription(Recorded):
    pass


class StubDeclareLaunchArgument(Recorded):
    pass


class StubLaunchConfiguration(Recorded):
    pass


class StubNode(Recorded):
    pass


class StubParameterValue(Recorded):
    pass


def stub_modules(share: Path) -> dict[str, types.ModuleType]:
    """The modules a launch file imports, made of the stand-ins; ``get_package_share_directory``
    answers ``share`` for this package and raises (as the real one does) for any other."""

    def get_package_share_directory(package: str) -> str:
        if package != PACKAGE:
            raise LookupError(f"package {package!r} not found")
        return str(share)

    def module(name: str, **attrs) -> types.ModuleType:
        mod = types.ModuleType(name)
        mod.__dict__.update(attrs)
        return mod

    return {
        "launch": module("launch", LaunchDescription=StubLaunchDescription),
        "launch.actions": module(
            "launch.actions", DeclareLaunchArgument=StubDeclareLaunchArgument
        ),
        "launch.substitutions": module(
            "launch.substitutions", LaunchConfiguration=StubLaunchConfiguration
        ),
        "launch_ros": module("launch_ros"),
        "launch_ros.actions": module("launch_ros.actions", Node=StubNode),
        "launch_ros.parameter_descriptions": module(
            "launch_ros.parameter_descriptions", ParameterValue=StubParameterValue
        ),
        "ament_index_python": module("ament_index_python"),
        "ament_index_python.packages": module(
            "ament_index_python.packages", get_package_share_directory=get_package_share_directory
        ),
    }


def coerce(text: str, value_type):
    """A launch argument's text as ``ParameterValue(value_type=...)`` makes it (launch's rules:
    YAML, with 1 and 0 accepted as booleans)."""
    if value_type is str:
        return text
    if value_type is bool:
        value = yaml.safe_load({"1": "true", "0": "false"}.get(text, text))
        assert isinstance(value, bool), f"{text!r} is no boolean"
        return value
    if value_type is not None:
        return value_type(text)
    return yaml.safe_load(text)


def resolve(value, config: dict[str, str]):
    """A stand-in's value with its launch configurations filled in from ``config``."""
    if isinstance(value, StubLaunchConfiguration):
        return config[value.args[0]]
    if isinstance(value, StubParameterValue):
        return coerce(resolve(value.args[0], config), value.kwargs.get("value_type"))
    if isinstance(value, (list, tuple)):
        return [resolve(v, config) for v in value]
    return value


def parameter(value, config: dict[str, str]):
    """A node parameter's value as launch_ros evaluates it: a bare substitution's text is read
    as YAML (the empty text stays a string), a ParameterValue is coerced to its value_type."""
    if isinstance(value, StubLaunchConfiguration):
        text = resolve(value, config)
        return yaml.safe_load(text) if text else text
    return resolve(value, config)


# -- one view of a launch file, from either reading ---------------------------------------------
@dataclass
class NodeView:
    package: str
    executable: str
    name: str
    namespace: str  # absolute; "/" for none
    param_files: list[str]
    params: dict  # the values set in the launch file (given after the files, so they win)
    remappings: list[tuple[str, str]]
    output: str


@dataclass
class LaunchView:
    arguments: dict[str, str]  # name: default
    descriptions: dict[str, str]
    nodes: dict[str, NodeView]  # by executable


def load(filename: str) -> types.ModuleType:
    path = LAUNCH_DIR / filename
    spec = importlib.util.spec_from_file_location("launch_file_" + path.name.split(".")[0], path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def absolute(namespace: str) -> str:
    return "/" + namespace.strip("/")


def stub_view(filename: str, overrides: dict[str, str], share: Path, monkeypatch) -> LaunchView:
    with monkeypatch.context() as m:
        for name, mod in stub_modules(share).items():
            m.setitem(sys.modules, name, mod)
        description = load(filename).generate_launch_description()
    assert isinstance(description, StubLaunchDescription)
    (entities,) = description.args
    arguments, descriptions, nodes = {}, {}, {}
    for entity in entities:
        if isinstance(entity, StubDeclareLaunchArgument):
            name = entity.args[0]
            arguments[name] = entity.kwargs["default_value"]
            descriptions[name] = entity.kwargs.get("description", "")
        else:
            assert isinstance(entity, StubNode), entity
    config = {**arguments, **overrides}
    for entity in entities:
        if not isinstance(entity, StubNode):
            continue
        kw = entity.kwargs
        params, files = {}, []
        for item in kw.get("parameters", []):
            if isinstance(item, dict):
                params.update({k: parameter(v, config) for k, v in item.items()})
            else:
                files.append(str(resolve(item, config)))
        nodes[kw["executable"]] = NodeView(
            package=kw["package"],
            executable=kw["executable"],
            name=kw["name"],
            namespace=absolute(resolve(kw.get("namespace", ""), config)),
            param_files=files,
            params=params,
            remappings=[tuple(resolve(r, config)) for r in kw.get("remappings", [])],
            output=kw.get("output", "log"),
        )
    return LaunchView(arguments, descriptions, nodes)


def real_view(filename: str, overrides: dict[str, str], share: Path, monkeypatch) -> LaunchView:
    # sorted apart by ruff, which takes the package's own launch/ folder for this module
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument
    from launch.launch_context import LaunchContext
    from launch.utilities import normalize_to_list_of_substitutions, perform_substitutions
    from launch_ros.actions import Node

    monkeypatch.setenv("AMENT_PREFIX_PATH", str(share.parents[1]))
    description = load(filename).generate_launch_description()
    assert isinstance(description, LaunchDescription)
    context = LaunchContext()
    context.launch_configurations.update(overrides)

    def text(value) -> str:
        if isinstance(value, str):
            return value
        return perform_substitutions(context, normalize_to_list_of_substitutions(value))

    arguments, descriptions, nodes = {}, {}, {}
    for entity in description.entities:
        if isinstance(entity, DeclareLaunchArgument):
            arguments[entity.name] = perform_substitutions(context, entity.default_value)
            descriptions[entity.name] = entity.description
            entity.execute(context)
            continue
        assert isinstance(entity, Node), entity
        # what Node.execute does before it starts the process: name, namespace, parameters
        # (dictionaries written to temporary files) and remappings expanded
        entity._perform_substitutions(context)
        params, files = {}, []
        for path, is_file in entity._Node__expanded_parameter_arguments:
            assert is_file, path
            if Path(path).name.startswith("launch_params_"):
                with open(path) as f:  # launch_ros writes a list as !!python/tuple
                    written = yaml.load(f, Loader=yaml.FullLoader)
                os.remove(path)
                assert list(written) == [entity.node_name]
                params.update(
                    {
                        k: list(v) if isinstance(v, tuple) else v
                        for k, v in written[entity.node_name]["ros__parameters"].items()
                    }
                )
            else:
                files.append(str(path))
        executable = text(entity.node_executable)
        nodes[executable] = NodeView(
            package=text(entity.node_package),
            executable=executable,
            name=entity.node_name.rsplit("/", 1)[-1],
            namespace=entity.expanded_node_namespace,
            param_files=files,
            params=params,
            remappings=[tuple(r) for r in entity.expanded_remapping_rules or []],
            output=text(entity.output),
        )
    return LaunchView(arguments, descriptions, nodes)


def real_launch_importable() -> bool:
    before = set(sys.modules)
    try:
        import launch.actions  # noqa: F401
        import launch_ros.actions  # noqa: F401
        import launch_ros.parameter_descriptions  # noqa: F401
    except ImportError:
        # leave nothing behind (the repository's own launch/ folder imports as a namespace)
        for name in set(sys.modules) - before:
            del sys.modules[name]
        return False
    return True


READINGS = [
    "stub",
    pytest.param(
        "real",
        marks=pytest.mark.skipif(
            not real_launch_importable(), reason="launch and launch_ros are not installed"
        ),
    ),
]


@pytest.fixture
def share(tmp_path) -> Path:
    """An ament prefix with this package's index marker and config files; its share dir."""
    prefix = tmp_path / "prefix"
    marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE
    marker.parent.mkdir(parents=True)
    marker.touch()
    share = prefix / "share" / PACKAGE
    (share / "config").mkdir(parents=True)
    for name in ("planner.yaml", "sim.yaml"):
        shutil.copy(REPO / "config" / name, share / "config" / name)
    return share


@pytest.fixture(params=READINGS)
def view(request, share, monkeypatch):
    read = stub_view if request.param == "stub" else real_view
    return lambda filename, **overrides: read(filename, overrides, share, monkeypatch)


@pytest.fixture(scope="module")
def setup_kwargs() -> dict:
    """What setup.py hands setuptools.setup, from running it in the repository."""
    captured = {}
    with pytest.MonkeyPatch.context() as m:
        m.setattr(setuptools, "setup", lambda **kw: captured.update(kw))
        m.chdir(REPO)
        runpy.run_path(str(REPO / "setup.py"))
    return captured


def console_scripts(setup_kwargs) -> set[str]:
    return {s.split("=")[0].strip() for s in setup_kwargs["entry_points"]["console_scripts"]}


# -- the launch files ---------------------------------------------------------------------------
def test_planner_launch_defaults(view, share, setup_kwargs):
    v = view("planner.launch.py")
    assert v.arguments == {
        "namespace": "",
        "use_sim_time": "false",
        "planning_frame": "",
        "points": "points",
        "params_file": str(share / "config" / "planner.yaml"),
    }
    assert all(v.descriptions.values())
    assert list(v.nodes) == ["planner"] and "planner" in console_scripts(setup_kwargs)
    node = v.nodes["planner"]
    assert (node.package, node.name, node.namespace) == (PACKAGE, "icgrasp_planner", "/")
    assert node.param_files == [str(share / "config" / "planner.yaml")]
    assert node.params == {"use_sim_time": False, "planning_frame": ""}
    assert node.remappings == [("points", "points")]
    assert node.output == "screen"


def test_planner_launch_arguments_reach_the_node(view, tmp_path):
    params = tmp_path / "mine.yaml"
    params.write_text("/**:\n  ros__parameters:\n    num_grasps: 8\n")
    node = view(
        "planner.launch.py",
        namespace="robot1",
        use_sim_time="true",
        planning_frame="base_link",
        points="/camera/depth/points",
        params_file=str(params),
    ).nodes["planner"]
    assert node.namespace == "/robot1"
    assert node.param_files == [str(params)]
    assert node.params == {"use_sim_time": True, "planning_frame": "base_link"}
    assert node.remappings == [("points", "/camera/depth/points")]


def test_sim_launch(view, share, setup_kwargs, tmp_path):
    v = view("sim.launch.py")
    assert v.arguments == {
        "namespace": "",
        "use_sim_time": "false",
        "object": "proc/mug_000",
        "params_file": str(share / "config" / "sim.yaml"),
    }
    assert all(v.descriptions.values())
    assert list(v.nodes) == ["sim"] and "sim" in console_scripts(setup_kwargs)
    node = v.nodes["sim"]
    assert (node.package, node.name, node.namespace) == (PACKAGE, "icgrasp_sim", "/")
    assert node.param_files == [str(share / "config" / "sim.yaml")]
    assert node.params == {"use_sim_time": False, "object": "proc/mug_000"}
    assert node.remappings == [] and node.output == "screen"

    params = tmp_path / "mine.yaml"
    params.write_text("/**:\n  ros__parameters:\n    seed: 3\n")
    node = view(
        "sim.launch.py",
        namespace="/robot1",
        use_sim_time="1",
        object="rand/0810",
        params_file=str(params),
    ).nodes["sim"]
    assert node.namespace == "/robot1" and node.param_files == [str(params)]
    assert node.params == {"use_sim_time": True, "object": "rand/0810"}


def test_demo_launch_wires_the_sim_to_the_planner(view, share, setup_kwargs):
    from icgrasp_ros.ros.sim_node import FRAME
    from icgrasp_ros.sim.executor import TABLE_PLANE

    v = view("demo.launch.py")
    assert v.arguments == {
        "namespace": "",
        "use_sim_time": "false",
        "object": "proc/mug_000",
        "planner_params_file": str(share / "config" / "planner.yaml"),
        "sim_params_file": str(share / "config" / "sim.yaml"),
    }
    assert all(v.descriptions.values())
    assert set(v.nodes) == {"planner", "sim"} <= console_scripts(setup_kwargs)
    planner, sim = v.nodes["planner"], v.nodes["sim"]
    assert (planner.name, sim.name) == ("icgrasp_planner", "icgrasp_sim")
    assert planner.package == sim.package == PACKAGE
    assert planner.param_files == [str(share / "config" / "planner.yaml")]
    assert sim.param_files == [str(share / "config" / "sim.yaml")]
    # the planner plans in the sim's cloud frame and keeps its grasps above the sim's table
    assert planner.params == {
        "use_sim_time": False,
        "planning_frame": FRAME,
        "support_plane": list(TABLE_PLANE),
    }
    assert sim.params == {"use_sim_time": False, "object": "proc/mug_000", "republish_after": 5.0}
    # one namespace, no remapping: the sim's points, grasps and outcome topics are the planner's
    assert planner.namespace == sim.namespace == "/"
    assert planner.remappings == sim.remappings == []

    v = view("demo.launch.py", namespace="robot1", use_sim_time="true", object="rand/0810")
    planner, sim = v.nodes["planner"], v.nodes["sim"]
    assert planner.namespace == sim.namespace == "/robot1"
    assert planner.params["use_sim_time"] is sim.params["use_sim_time"] is True
    assert sim.params["object"] == "rand/0810"


# -- installation -------------------------------------------------------------------------------
def test_launch_files_and_config_are_installed(setup_kwargs):
    data = dict(setup_kwargs["data_files"])
    assert sorted(data[f"share/{PACKAGE}/launch"]) == sorted(f"launch/{f}" for f in LAUNCH_FILES)
    assert {"config/planner.yaml", "config/sim.yaml"} <= set(data[f"share/{PACKAGE}/config"])
    assert sorted(p.name for p in LAUNCH_DIR.glob("*.launch.py")) == sorted(LAUNCH_FILES)


def test_package_xml_declares_the_launch_and_python_dependencies():
    root = ET.parse(REPO / "package.xml").getroot()
    assert root.get("format") == "3"
    exec_deps = {e.text for e in root.iter("exec_depend")}
    assert {"launch", "launch_ros", "ament_index_python", "rclpy"} <= exec_deps
    assert {
        "python3-numpy",
        "python3-scipy",
        "python3-yaml",
        "python3-matplotlib",
        "python3-tqdm",
        "python3-torch",
        "python3-trimesh-pip",
        "python3-mujoco-pip",
    } <= exec_deps
    assert "python3-pytest" in {e.text for e in root.iter("test_depend")}
    assert root.find("export/build_type").text == "ament_python"
