"""The software a result was made with: the versions of the packages that decide its bits.

A trial's physics (PyBullet), the tutor's inverse kinematics (NumPy), the rendered camera image
(OpenCV) and the robot's model (icub-models) can each change a borderline grasp, so `collect.json`
and the reproduction's state file record them beside the machine: two folders collected with the
same code and seed on different installs can then be told apart by more than their contents.
"""

from __future__ import annotations

import platform
from importlib import metadata

# distributions whose version is recorded (their PyPI names)
PACKAGES = ("torch", "pybullet", "numpy", "opencv-python-headless", "icub-models", "mcap")


def package_versions() -> dict[str, str | None]:
    """Python's version and each of `PACKAGES`' installed version (None where not installed)."""
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions
