"""Benchmark: one 64x48 left-eye frame of the scene, decimated robot vs the shipped iCub meshes.

    python bench/bench_render.py [--frames 200]

The scenes are built in the same run, point the eye at the same table view (the arm reaching
into it) and render with PyBullet's TinyRenderer; prints the median milliseconds per frame and the
speed-ups: decimation against the shipped meshes, and the empty visuals of the links the eye never
sees (robot.UNSEEN_VISUALS) against drawing them (same pixels, checked here too).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from vmdnn_cli import scene as scene_module
from vmdnn_cli.robot import derive_urdf
from vmdnn_cli.scene import HOME, VMDNNScene
from vmdnn_cli.splits import make_split


def time_frames(env: VMDNNScene, n: int) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        env.render_frame()
        times.append(time.perf_counter() - t0)
    return 1000 * statistics.median(times)


def build(**derive) -> VMDNNScene:
    original = scene_module.derive_urdf
    scene_module.derive_urdf = lambda: derive_urdf(**derive)
    try:
        env = VMDNNScene()
    finally:
        scene_module.derive_urdf = original
    env.reset(options={"spec": make_split("tr")[0]})
    look = HOME.copy()
    look[7:9] = (-35.0, -10.0)  # at the table
    look[:7] = (-40.0, 30.0, 20.0, 60.0, 0.0, 0.0, 0.0)  # the arm reaching into view
    for _ in range(10):
        env.step(look)
    return env


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    args = ap.parse_args()
    variants = {
        "shipped meshes (baseline)": {"full_meshes": True},
        "decimated, unseen drawn": {"draw_unseen": True},
        "decimated (vmdnn)": {},
    }
    results, frames = {}, {}
    for name, derive in variants.items():
        env = build(**derive)
        time_frames(env, 10)  # warm-up
        results[name] = time_frames(env, args.frames)
        frames[name] = env.render_frame()
        env.close()
        print(f"{name:28s} {results[name]:7.3f} ms/frame  (mean intensity {np.mean(frames[name]):.1f})")
    base, drawn, ours = results.values()
    same = np.array_equal(frames["decimated, unseen drawn"], frames["decimated (vmdnn)"])
    print(f"speed-up: {base / ours:.1f}x over the shipped meshes; {drawn / ours:.2f}x over drawing the unseen links"
          f" (same pixels: {same})   target: <= 2 ms per frame -> {'met' if ours <= 2.0 else 'NOT met'}")


if __name__ == "__main__":
    main()
