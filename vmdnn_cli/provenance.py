"""What a result was made with: the package versions and the processor that decide its bits.

A trial's physics (PyBullet), the tutor's inverse kinematics (NumPy), the rendered camera image
(OpenCV) and the robot's model (icub-models) can each change a borderline grasp, so `collect.json`
and the reproduction's state file record them beside the machine: two folders collected with the
same code and seed on different installs can then be told apart by more than their contents.
The processor counts too: the same versions on two AMD EPYC machines have lifted different TR
trials at the first plan (docs/scene.md), so the CPU's model and the SIMD extensions NumPy
dispatches to are recorded beside them.
"""

from __future__ import annotations

import platform
from importlib import metadata

# distributions whose version is recorded (their PyPI names)
PACKAGES = ("torch", "pybullet", "numpy", "opencv-python-headless", "icub-models", "mcap")


def cpu() -> dict[str, str | list[str] | None]:
    """The processor's name, family, model and stepping (Linux's /proc/cpuinfo) and the SIMD extensions NumPy found on it."""
    fields: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo") as f:  # the first processor's block: name, family, model, stepping
            for ln in f:
                key, _, value = ln.partition(":")
                if not ln.strip():
                    break
                fields.setdefault(key.strip(), value.strip())
    except OSError:
        pass
    model = fields.get("model name")
    if model and "cpu family" in fields:
        model += f" (family {fields['cpu family']}, model {fields.get('model')}, stepping {fields.get('stepping')})"
    try:
        from numpy._core._multiarray_umath import __cpu_features__  # NumPy 2's runtime dispatch table
        simd = sorted(k for k, found in __cpu_features__.items() if found)
    except ImportError:
        simd = None
    return {"model": model or platform.processor() or platform.machine(), "numpy_simd": simd}


def package_versions() -> dict[str, str | None]:
    """Python's version and each of `PACKAGES`' installed version (None where not installed)."""
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions
