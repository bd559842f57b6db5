"""ament_python package: `colcon build` in a ROS 2 Jazzy workspace, or `pip install -e .`."""

import os
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "pls_planner"


def tree(folder: str, pattern: str = "*"):
    """data_files entries installing ``folder`` (files matching ``pattern``, subfolders kept)
    under share/pls_planner."""
    by_dir: dict[str, list[str]] = {}
    for f in glob(f"{folder}/**/{pattern}", recursive=True):
        if os.path.isfile(f):
            by_dir.setdefault(os.path.dirname(f), []).append(f)
    return [(f"share/{PACKAGE}/{d}", sorted(files)) for d, files in sorted(by_dir.items())]


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml", "LICENSE"]),
        *tree("launch", "*.launch.py"),
        *tree("config", "*.yaml"),
        *tree("urdf", "*.urdf"),
        *tree("models"),
        *tree("data/problems", "*.jsonl"),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="pls_planner project maintainers",
    maintainer_email="pls-planner-maintainers@project.invalid",  # a project address, not a person's
    description="Planning with Learned Subgoals (PLS) for a UR10e beside a moving arm",
    license="BSD-3-Clause",
    license_files=["LICENSE"],
    entry_points={
        "console_scripts": [
            "pls = pls_planner.cli:main",
            "pls_planner = pls_planner.ros.node:main",
            "pls_sim = pls_planner.ros.sim:main_driver",
            "pls_other_arm = pls_planner.ros.sim:main_other_arm",
        ],
    },
)
