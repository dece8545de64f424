"""Simulator frame times: the legacy polygon renderer (baseline) against the ray caster on the
issue-12 suites, medians over the same scenes in one process.

    python bench/bench_sim.py [--scenes 8] [--repeat 3]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from assys.sim import Renderer, RenderOptions, default_rig, random_scene  # noqa: E402
from assys.sim.scenarios_perception import detection_suite, empty_suite, mixed_suite  # noqa: E402


def frame_ms(renderer, scenes, repeat: int) -> float:
    for s in scenes:  # warm-up: floors, textures, per-light tables
        renderer.render(s, 0)
    samples = []
    for _ in range(repeat):
        for s in scenes:
            for v in range(3):
                t0 = time.perf_counter()
                renderer.render(s, v)
                samples.append(time.perf_counter() - t0)
    return 1000 * float(np.median(samples))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    rig = default_rig()
    r = Renderer(rig.cameras, RenderOptions(noise_sigma=2.0, jpeg_quality=80), seed=1)
    rng = np.random.default_rng(0)
    legacy = [random_scene(rng, n_clutter=2) for _ in range(args.scenes)]
    suites = {
        "legacy random_scene (polygon renderer, baseline)": legacy,
        "detection_suite (ray cast)": list(detection_suite(1, args.scenes)),
        "empty_suite (ray cast)": list(empty_suite(1, args.scenes)),
        "mixed_suite (ray cast)": list(mixed_suite(1, args.scenes)),
    }
    base = None
    for name, scenes in suites.items():
        ms = frame_ms(r, scenes, args.repeat)
        base = ms if base is None else base
        print(f"{name:52s} median {ms:7.1f} ms per 640x480 frame  (x{ms / base:.1f} baseline)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
