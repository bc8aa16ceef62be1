"""How much a camera-fitted entropy model alone could save: the shipped densities against per-channel histograms.

The base encoder's rounded latents (y - median, per channel) of the first 8
frames of the clip give one histogram per latent channel (+0.5 smoothing over
the range the adaptation and test symbols span); the unseen frames 50, 100, 150
and 200 are coded with those histograms (ideal code lengths) and with the
shipped densities (-log2 of their likelihoods). A bound on what adapting the
entropy model alone (``pacp finetune --adapt entropy``) can gain, side
information not counted; docs/rsu_finetuning.md quotes it.

    python scripts/rsu_entropy_bound.py [--video ../shared/data/dashcam/solidWhiteRight.mp4]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--video", type=Path, default=REPO.parent / "shared" / "data" / "dashcam" / "solidWhiteRight.mp4")
    p.add_argument("--lmbdas", type=float, nargs="+", default=[0.00045, 0.0074, 0.123, 0.5])
    args = p.parse_args(argv)

    import numpy as np
    import torch

    from pacp_codec.codec import DEFAULT_CHECKPOINT
    from pacp_codec.checkpoint import load_model
    from pacp_codec.image import pad_to_multiple, to_tensor
    from pacp_training.frames import read_frames

    torch.set_num_threads(1)
    model, _ = load_model(DEFAULT_CHECKPOINT)
    adapt = read_frames(args.video, 0, 1, 8)
    unseen = read_frames(args.video, 50, 50, 4)

    def latents(frames: dict, lmbda: float) -> tuple[torch.Tensor, float]:
        symbols, bits = [], 0.0
        with torch.no_grad():
            for rgb in frames.values():
                x, _ = pad_to_multiple(to_tensor(rgb), 16)
                y, gain = model.analysis(x, lmbda)
                _, likelihoods = model.entropy_bottleneck(y, gain)
                symbols.append(torch.round(y - model.entropy_bottleneck.medians(gain))[0])
                bits += float(-torch.log2(likelihoods).sum())
        return torch.stack(symbols), bits

    pixels = sum(f.shape[0] * f.shape[1] for f in unseen.values())
    for lmbda in args.lmbdas:
        train, _ = latents(adapt, lmbda)
        test, shipped = latents(unseen, lmbda)
        ideal = 0.0
        for c in range(train.shape[1]):
            lo = int(min(train[:, c].min(), test[:, c].min()))
            hi = int(max(train[:, c].max(), test[:, c].max()))
            hist = np.full(hi - lo + 1, 0.5)
            values, counts = torch.unique(train[:, c], return_counts=True)
            for v, k in zip(values.tolist(), counts.tolist()):
                hist[int(v) - lo] += k
            ideal += float(-np.log2(hist / hist.sum())[(test[:, c].flatten().long() - lo).numpy()].sum())
        print(f"λ {lmbda:g}: shipped densities {shipped / pixels:.4f} bpp, histograms of the 8 frames "
              f"{ideal / pixels:.4f} bpp ({ideal / shipped - 1:+.1%})")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(REPO))
    sys.exit(main())
