"""ament_python package icgrasp_ros; also a plain pip package (ROS 2 Jazzy from PyPI wheels)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "icgrasp_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
    ],
    package_data={PACKAGE: ["data/*.npz", "data/**/*.npz", "checkpoints/*.pt"]},
    python_requires=">=3.10",
    install_requires=[
        "ros-jazzy-rclpy",
        "ros-jazzy-common-interfaces",
        "ros-jazzy-rmw-fastrtps-cpp",
        "torch>=2.2,<3",
        "mujoco>=4.1,<5",
        "numpy>=1.24,<3",
        "scipy>=1.10",
        "trimesh>=4.0",
        "tqdm>=4.60",
        "matplotlib>=3.7",
        "pyyaml>=5",
        # cloud files: icgrasp plan reads .ply and .pcd
        "plyfile>=1.0",
        "pypcd4>=1.0",
    ],
    extras_require={
        # e3nn: the reference the equivariant layer is tested and benchmarked against; viser:
        # the view's server is tested too
        "test": [
            "pytest>=7",
            "colcon-common-extensions",
            "ros-jazzy-ament-package",
            "e3nn>=0.5",
            "ruff>=0.6",
            "viser>=1.1",
        ],
        "bench": ["e3nn>=0.5"],
        # icgrasp plan --view: the plan in the browser
        "view": ["viser>=1.1"],
        "data": ["pybullet>=3.2"],
    },
    zip_safe=True,
    maintainer="icgrasp_ros developers",
    maintainer_email="dev@icgrasp.invalid",
    description=(
        "SE(3)-equivariant flow-matching grasp planner with in-context adaptation, and its "
        "MuJoCo twin."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "icgrasp = icgrasp_ros.cli.main:main",
            "planner = icgrasp_ros.ros.planner_node:main",
            "sim = icgrasp_ros.ros.sim_node:main",
        ],
    },
)
