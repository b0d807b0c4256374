"""What tells a trained discriminator real from fake? Its scores on real views resampled by sub-pixel shifts.

Loads a checkpoint of a GAN preset, draws ``--windows`` training windows of
its shard set (no augmentation), and prints the discriminator's mean score
(PatchGAN: 1 = real, 0 = fake; WGAN: higher = more real) on

- the real target frames and the synthesized views it is trained to tell apart,
- the real targets resampled by bilinear interpolation at a sub-pixel shift
  (half a pixel both ways, half a pixel sideways, a random shift per image),
  which blurs them as the warp blurs its views, and by a whole pixel, which
  moves them without blurring, and sampled at each fake's own grid (``w_gan_real=warped``),

with the networks in training mode (as the generator's GAN term sees them)
and in eval mode. A real view scored as fake once it is resampled by half a
pixel, and as real again after a whole-pixel shift, means the discriminator
tells fakes by the sampler's blur (docs/notes/discriminator-blur-cues.md).

    python bench/critic_cues.py RUN/checkpoints/last.pt [--data SHARDS] [--windows 16] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument("--data", type=Path, default=None, help="shard set (default: the run's own)")
    ap.add_argument("--windows", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from savo.geometry import subpixel_shift
    from savo.train.builders import loss_weights_from
    from savo.train.checkpoint import load_system
    from savo.train.data import ShardWindows, collate_windows
    from savo.train.losses import gan_fake, gan_lowpass, gan_real

    system, description = load_system(args.checkpoint)
    if system.discriminator is None:
        raise SystemExit(f"{args.checkpoint}: preset {description['preset']['name']!r} has no discriminator.")
    cfg = description["config"]
    windows = ShardWindows(args.data or Path(cfg["data"]), "train", cfg["seq_len"], size=tuple(cfg["size"]))
    pick = torch.randperm(len(windows), generator=torch.Generator().manual_seed(args.seed))[:args.windows]
    batch = collate_windows([windows[int(i)] for i in pick])
    weights = loss_weights_from(description)
    g = torch.Generator().manual_seed(args.seed + 1)
    rows = {}
    for mode in ("eval", "train"):  # eval first: a training-mode pass updates BatchNorm's running averages
        system.train(mode == "train")
        with torch.no_grad():
            out = system.losses(batch, weights)
            real = out.preds["target"].flatten(0, 1)
            n = real.shape[0]

            def shifted(dx: float, dy: float) -> torch.Tensor:
                return subpixel_shift(real, torch.tensor([[dx, dy]]).expand(n, 2))

            views = {"real": real, "fake": gan_fake(out.preds), "real, 0.5 px both ways": shifted(0.5, 0.5),
                     "real, 0.5 px sideways": shifted(0.5, 0.0), "real, random sub-pixel shift":
                     subpixel_shift(real, torch.rand(n, 2, generator=g)),
                     "real, 1 px both ways": shifted(1.0, 1.0),  # a whole pixel: moved, not blurred
                     "real, sampled at the fake's grid": gan_real(out.preds, "warped")}
            # the discriminator judges its views after the run's low-pass (w_gan_blur), as in training
            rows[mode] = {name: float(system.discriminator(gan_lowpass(v, weights.gan_blur)).mean())
                          for name, v in views.items()}
    print(f"| view | score, training mode | score, eval mode |\n|---|---|---|")
    for name in rows["eval"]:
        print(f"| {name} | {rows['train'][name]:+.3f} | {rows['eval'][name]:+.3f} |")
    print(json.dumps({"checkpoint": str(args.checkpoint), "gan_real": weights.gan_real, "gan_blur": weights.gan_blur,
                      "scores": rows}))


if __name__ == "__main__":
    main()
