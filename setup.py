"""ament_python package: `colcon build` in a ROS 2 Jazzy workspace, or `pip install -e .`."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "pls_planner"


def data(folder: str, pattern: str = "*"):
    return (f"share/{PACKAGE}/{folder}", [f for f in glob(f"{folder}/{pattern}")])


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        data("config", "*.yaml"),
        data("urdf", "*.urdf"),
        data("models"),
        data("data/problems", "*.jsonl"),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="pls_planner maintainers",
    maintainer_email="pls-planner@example.com",
    description="Planning with Learned Subgoals (PLS) for a UR10e beside a moving arm",
    license="BSD-3-Clause",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "pls = pls_planner.cli:main",
        ],
    },
)
