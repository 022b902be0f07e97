"""Panoramic world renderer, PanoramaFeatures throughput, steerable pyramid vs pyrtools.

Targets (issue 3): >= 50 rendered 480 x 480 donuts per second; >= 300 images/s
for 480 x 480 donut -> panorama -> fft + hist + sp features on 2 cores; the
steerable pyramid against ``pyrtools.pyramids.SteerablePyramidFreq`` (the
anchor, bench extra only) on the same image, as a time ratio, with the largest
coefficient difference.

Run: python benchmarks/bench_panorama.py [--quick]
"""

import os
import platform
import sys
import time

import numpy as np
from _timing import best_of

from sklearn_predmodels.datasets import make_panoramic_world
from sklearn_predmodels.feature_extraction import PanoramaFeatures, steerable_pyramid


def bench_render(n):
    make_panoramic_world(grid_shape=(2, 1), random_state=0)  # warm the caches
    start, cpu = time.perf_counter(), time.process_time()
    world = make_panoramic_world(n_positions=n, random_state=0)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    print(
        f"render  {n} donuts 480x480: {n / wall:7.1f} images/s wall, "
        f"{n / cpu:7.1f} images/s per CPU-second (target >= 50)"
    )
    return world


def bench_features(world, n_images):
    reps = int(np.ceil(n_images / len(world.images)))
    images = np.concatenate([world.images] * reps)[:n_images]
    geometry = dict(
        center=world.center,
        inner_radius=world.inner_radius,
        outer_radius=world.outer_radius,
    )
    for pano_shape in [(128, 512), (128, 128)]:
        for n_jobs in (1, 2):
            pf = PanoramaFeatures(
                panorama_shape=pano_shape, n_jobs=n_jobs, batch_size=64, **geometry
            ).fit(images[:2])
            start, cpu = time.perf_counter(), time.process_time()
            pf.transform(images)
            wall, cpu = time.perf_counter() - start, time.process_time() - cpu
            print(
                f"features fft+hist+sp, panorama {pano_shape[0]}x{pano_shape[1]}, "
                f"n_jobs={n_jobs}: {n_images / wall:7.1f} images/s wall, "
                f"{n_images / cpu:7.1f} per CPU-second (target >= 300 on 2 cores)"
            )


def bench_pyramid():
    try:
        import pyrtools as pt
    except ImportError:
        print("pyrtools not installed (bench extra): pyramid comparison skipped")
        return
    rng = np.random.default_rng(0)
    print(
        f"{'image':>10} {'ours [ms]':>10} {'pyrtools [ms]':>14} {'ratio':>7} {'max |d|':>9}"
    )
    for shape in [(64, 256), (128, 512), (256, 256)]:
        image = rng.random(shape)
        ours, _ = best_of(lambda image=image: steerable_pyramid(image, 4, 6))
        anchor, _ = best_of(
            lambda image=image: pt.pyramids.SteerablePyramidFreq(
                image, height=4, order=5
            )
        )
        pyr = steerable_pyramid(image, 4, 6)
        ref = pt.pyramids.SteerablePyramidFreq(image, height=4, order=5)
        # pyrtools' unnormalised FFT scales scale s by 2^s; its masks are tables
        diff = max(
            np.abs(ref.pyr_coeffs[(s, o)] / 2**s - pyr["bands"][s][o]).max()
            for s in range(4)
            for o in range(6)
        )
        print(
            f"{shape[0]:>4}x{shape[1]:<5} {1e3 * ours:10.2f} {1e3 * anchor:14.2f} "
            f"{anchor / ours:7.2f} {diff:9.1e}"
        )


def main():
    quick = "--quick" in sys.argv
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"load {os.getloadavg()[0]:.2f}"
    )
    world = bench_render(40 if quick else 207)
    bench_features(world, 128 if quick else 1024)
    bench_pyramid()
    print(f"load at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
