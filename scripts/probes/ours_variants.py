"""Diagnostic variants of `ours` for issue 14 (why the decoder ignores the object).

Not methods of the benchmark: load them as plugins for one run each, e.g.

    VIEWBENCH_PLUGINS=ours_variants PYTHONPATH=scripts/probes \
        bench run --method probe_dec2 --labels 10 --category car --seed 0 --threads 1 --json

probe_dec2: f_d starts from a 2x2 map (4 upsampling blocks), as the paper's 64 px leaves;
probe_widedec: f_d four times as wide; probe_unrotated: f_d gets f_e(I) unrotated next to
the camera (not the paper's method: it asks whether the rotation is what loses identity).
"""
import torch
from torch import nn
from torch.nn import functional as F

from methods import nets_torch as nets
from methods.ours_torch import Ours


class Decoder2(nn.Module):
    def __init__(self, image_size, width, inputs, blocks=4):
        super().__init__()
        self.side = image_size // 2**blocks
        self.channels = width * 2 ** (blocks - 1)
        self.fc = nn.Linear(inputs, self.channels * self.side * self.side)
        layers, cin = [], self.channels
        for block in reversed(range(blocks)):
            cout = width * 2 ** max(block - 1, 0)
            layers += [nn.Upsample(scale_factor=2, mode="nearest")]
            layers += nets.conv_bn_relu(cin, cin) + nets.conv_bn_relu(cin, cout)
            cin = cout
        self.features = nn.Sequential(*layers)
        self.to_rgb = nn.Conv2d(cin, 3, 3, 1, 1)

    def forward(self, code):
        x = F.relu(self.fc(code)).view(-1, self.channels, self.side, self.side)
        return torch.sigmoid(self.to_rgb(self.features(x)))


class OursDec2(Ours):
    """Probe: ours, decoder from 2x2."""
    name = "probe_dec2"

    def build(self, data):
        networks = super().build(data)
        networks["decoder"] = Decoder2(data.image_size, self.run.width, 3 * self.options.points)
        return networks


class OursWideDecoder(Ours):
    """Probe: ours, decoder 4x as wide."""
    name = "probe_widedec"

    def build(self, data):
        networks = super().build(data)
        networks["decoder"] = nets.ConvDecoder(data.image_size, 4 * self.run.width,
                                               3 * self.options.points)
        return networks


class OursUnrotated(Ours):
    """Probe (not the paper): the decoder gets f_e(I) unrotated next to f_v(I')."""
    name = "probe_unrotated"

    def build(self, data):
        networks = super().build(data)
        networks["decoder"] = nets.ConvDecoder(data.image_size, self.run.width,
                                               3 * self.options.points + 3)
        return networks

    def reconstruct(self, source, camera_positions):
        code = self.networks.encoder(source)
        return self.networks.decoder(torch.cat([code, nets.unit(camera_positions)], 1))
