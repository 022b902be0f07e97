"""Panoramic world renderer, PanoramaFeatures throughput, steerable pyramid vs pyrtools.

Targets: >= 50 rendered 480 x 480 donuts per second; >= 300 images/s
for 480 x 480 donut -> panorama -> fft + hist + sp features on 2 cores; the
steerable pyramid against ``pyrtools.pyramids.SteerablePyramidFreq`` (the
anchor, bench extra only) on the same image, as a time ratio, with the largest
coefficient difference.

Run: python benchmarks/bench_panorama.py [--quick] [--write]
"""

import sys
import time

import numpy as np
from _timing import Report, best_of

from sklearn_predmodels.datasets import make_panoramic_world
from sklearn_predmodels.feature_extraction import PanoramaFeatures, steerable_pyramid


def bench_render(report, n):
    make_panoramic_world(grid_shape=(2, 1), random_state=0)  # warm the caches
    start, cpu = time.perf_counter(), time.process_time()
    world = make_panoramic_world(n_positions=n, random_state=0)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    report.table(
        ["task", "images/s (wall)", "images per CPU-second", "target"],
        [
            [
                f"render {n} donuts 480 x 480",
                f"{n / wall:.1f}",
                f"{n / cpu:.1f}",
                ">= 50",
            ]
        ],
    )
    return world


def bench_features(report, world, n_images):
    reps = int(np.ceil(n_images / len(world.images)))
    images = np.concatenate([world.images] * reps)[:n_images]
    geometry = dict(
        center=world.center,
        inner_radius=world.inner_radius,
        outer_radius=world.outer_radius,
    )
    rows = []
    for pano_shape in [(128, 512), (128, 128)]:
        for n_jobs in (1, 2):
            pf = PanoramaFeatures(
                panorama_shape=pano_shape, n_jobs=n_jobs, batch_size=64, **geometry
            ).fit(images[:2])
            start, cpu = time.perf_counter(), time.process_time()
            pf.transform(images)
            wall, cpu = time.perf_counter() - start, time.process_time() - cpu
            rows.append(
                [
                    f"donut 480^2 -> panorama {pano_shape[0]} x {pano_shape[1]} -> "
                    f"fft+hist+sp, `n_jobs={n_jobs}`",
                    f"{n_images / wall:.1f}",
                    f"{n_images / cpu:.1f}",
                    ">= 300 on 2 cores",
                ]
            )
    report.table(["task", "images/s (wall)", "images per CPU-second", "target"], rows)


def bench_pyramid(report):
    try:
        import pyrtools as pt
    except ImportError:
        report.text("pyrtools not installed (bench extra): pyramid comparison skipped")
        return
    rng = np.random.default_rng(0)
    rows = []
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
        rows.append(
            [
                f"{shape[0]} x {shape[1]}",
                f"{1e3 * ours:.2f}",
                f"{1e3 * anchor:.2f}",
                f"{anchor / ours:.2f}",
                f"{diff:.1e}",
            ]
        )
    report.table(
        [
            "steerable pyramid, 4 scales x 6 orientations",
            "ours [ms]",
            "`pyrtools.SteerablePyramidFreq` [ms]",
            "pyrtools / ours",
            "max abs difference",
        ],
        rows,
    )


def main():
    quick = "--quick" in sys.argv
    report = Report("panorama", "Panoramic world and PanoramaFeatures")
    world = bench_render(report, 40 if quick else 207)
    bench_features(report, world, 128 if quick else 1024)
    bench_pyramid(report)
    report.finish()


if __name__ == "__main__":
    main()
