"""CLIP gaze-crop features: the library's throughput against the bare model on the same batches.

    python tests/bench/bench_features.py [--crops 512] [--batch 128]

Both run open_clip ViT-B-32 (random weights: the numbers do not depend on them) under the same
autocast; the library also crops from full frames and preprocesses, so the ratio shows whether
cropping and preprocessing are a bottleneck (target >= 0.9).
"""

import argparse
import time

import numpy as np
import torch

from gazegoal.data.dataset import Demo
from gazegoal.segmentation.features import ClipFeatures


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--crops", type=int, default=512)
    parser.add_argument("--batch", type=int, default=128)
    args = parser.parse_args()
    clip = ClipFeatures(pretrained=None, batch_size=args.batch)
    n = args.crops // 2  # two eyes per step
    rng = np.random.default_rng(0)
    images = rng.integers(0, 255, (n, 180, 320, 3), dtype=np.uint8)
    gaze = rng.uniform(100, 1100, (n, 4))
    demo = Demo("bench", gaze, (1280, 720), left_images=images, right_images=images)

    x = torch.randn(args.batch, 3, clip.resolution, clip.resolution)
    with torch.inference_mode(), clip._autocast():
        clip.model.encode_image(x)  # warm-up
        t0 = time.perf_counter()
        for _ in range(args.crops // args.batch):
            clip.model.encode_image(x)
        bare = (args.crops // args.batch) * args.batch / (time.perf_counter() - t0)

    warm = Demo("warm", gaze[: args.batch], (1280, 720), left_images=images[: args.batch],
                right_images=images[: args.batch])
    clip.demo_features(warm, gaze[: args.batch], crop=256, window=20)  # warm-up, like the bare model's
    t0 = time.perf_counter()
    clip.demo_features(demo, gaze, crop=256, window=20)
    ours = 2 * n / (time.perf_counter() - t0)
    print(f"bare model {bare:.1f} crops/s, gazegoal features {ours:.1f} crops/s, ratio {ours / bare:.2f} "
          f"(batch {args.batch}, device {clip.device})")


if __name__ == "__main__":
    main()
