"""Diagnostic for issue 14: can ours' f_d paint a car's colour when it is handed it?

Trains f_d alone on car images of the default profile. Its input is the target's true
camera position and 4x its true chroma (mean R - G and B - G over object pixels), so no
encoder is involved; it prints the validation L2 and the chroma R² of the decoded images
(1: every car gets its own colour, 0: all the same) and saves [target, decoded] rows to
/tmp/probe/decoder_colour_VARIANT.png.

    .venv/bin/python scripts/probes/decoder_colour.py VARIANT [STEPS]

VARIANT is "+"-joined, each changing f_d as it was before the fix (no colour offset):
  base      unchanged: width 8, so 8 channels in the last two blocks
  nobn      no batch norm (convolutions with biases)
  gn        GroupNorm(1) in place of batch norm
  w16       every block twice as wide
  up4       start from a 4x4 map (three upsampling blocks)
  nofcrelu  no ReLU after the first fully connected layer
  wideout   at least 32 channels in every block (the paper's C=32 ends with 32)
  offset    add the image-wide colour offset that nets_torch.ConvDecoder now has
"""

import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from bench import plots
from methods import nets_torch as nets

sys.path.insert(0, str(Path(__file__).parent))
from colour_rotation import car_splits, chroma, tensor, torch_chroma  # noqa: E402

INPUTS = 5  # camera position (3) + chroma (2)


def block(variant: set[str], cin: int, cout: int) -> list[nn.Module]:
    if "nobn" in variant:
        return [nn.Conv2d(cin, cout, 3, 1, 1), nn.ReLU()]
    if "gn" in variant:
        return [nn.Conv2d(cin, cout, 3, 1, 1, bias=False), nn.GroupNorm(1, cout), nn.ReLU()]
    return nets.conv_bn_relu(cin, cout)


class Decoder(nn.Module):
    """nets_torch.ConvDecoder as it was before issue 14's fix, with the variants above."""

    def __init__(self, variant: set[str], width: int):
        super().__init__()
        self.variant = variant
        blocks = 3 if "up4" in variant else nets.BLOCKS
        self.side, self.channels = 32 // 2**blocks, width * 2 ** (blocks - 1)
        self.fc = nn.Linear(INPUTS, self.channels * self.side**2)
        layers, cin = [], self.channels
        for b in reversed(range(blocks)):
            cout = width * 2 ** max(b - 1, 0)
            if "wideout" in variant:
                cout = max(cout, 32)
            layers += [nn.Upsample(scale_factor=2)] + block(variant, cin, cin) \
                + block(variant, cin, cout)
            cin = cout
        self.features = nn.Sequential(*layers)
        self.to_rgb = nn.Conv2d(cin, 3, 3, 1, 1)
        self.offset = nn.Sequential(nn.Linear(INPUTS, 8 * width), nn.ReLU(),
                                    nn.Linear(8 * width, 3))

    def forward(self, code):
        x = self.fc(code)
        if "nofcrelu" not in self.variant:
            x = F.relu(x)
        logits = self.to_rgb(self.features(x.view(-1, self.channels, self.side, self.side)))
        if "offset" in self.variant:
            logits = logits + self.offset(code)[:, :, None, None]
        return torch.sigmoid(logits)


def main(variant_text: str, steps: int) -> None:
    variant = set(variant_text.split("+"))
    prepared, train, val = car_splits()
    decoder = Decoder(variant, 2 * prepared.cfg.width if "w16" in variant
                      else prepared.cfg.width)

    def code(target, cameras):
        return torch.cat([cameras, 4 * torch_chroma(target)], 1)

    optimizer = torch.optim.Adam(decoder.parameters(), 1e-3)
    rng, views, started = np.random.default_rng(0), train.images.shape[1], time.time()
    for step in range(steps):
        models, view = rng.integers(train.num_models, size=64), rng.integers(views, size=64)
        target = tensor(train.images[models, view])
        cameras = torch.from_numpy(train.positions[models, view].astype(np.float32))
        loss = ((decoder(code(target, cameras)) - target) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if step % 250 == 0:
            print(step, round(loss.item(), 5), f"{time.time() - started:.0f}s", flush=True)
    target = tensor(val.images[:, 3])
    cameras = torch.from_numpy(val.positions[:, 3].astype(np.float32))
    truth = target.permute(0, 2, 3, 1).numpy()
    mask = truth.min(-1) < 0.9
    wanted = chroma(truth, mask)
    decoder.eval()
    with torch.no_grad():
        decoded = decoder(code(target, cameras))
    got = chroma(decoded.permute(0, 2, 3, 1).numpy(), mask)
    r2 = 1 - ((wanted - got) ** 2).sum(0) / ((wanted - wanted.mean(0)) ** 2).sum(0)
    print(f"{variant_text} {steps} steps: val L2 {((decoded - target) ** 2).mean().item():.4f}, "
          f"chroma R² (R-G, B-G) {r2.round(3)}, {time.time() - started:.0f}s")
    rows = [[t, d] for t, d in zip(truth[:8], decoded.permute(0, 2, 3, 1).numpy()[:8],
                                   strict=True)]
    Path("/tmp/probe").mkdir(exist_ok=True)
    plots.image_grid(rows, f"/tmp/probe/decoder_colour_{variant_text}.png")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 1000)
