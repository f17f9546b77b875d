"""Throwaway: decoder alone, input = [true camera, 4*true chroma]; can it paint colour? VARIANT STEPS"""
import sys, time
import numpy as np, torch
from torch import nn
from torch.nn import functional as F
from bench import runner, plots
from bench.config import resolve
from methods import nets_torch as nets
sys.path.insert(0, "/work/main/scripts/probes")
from colour_rotation import chroma, torch_chroma

variant, steps = set(sys.argv[1].split("+")), int(sys.argv[2])
torch.set_num_threads(1); torch.manual_seed(0)
p = runner.prepare(resolve({"method": "ours", "labels": 10, "seed": 0}), render_quiet=True)
train, val = p.splits.train, p.splits.val
W = 16 if "w16" in variant else p.cfg.width
IN = 5

def block(cin, cout):
    if "nobn" in variant:
        return [nn.Conv2d(cin, cout, 3, 1, 1), nn.ReLU()]
    if "gn" in variant:
        return [nn.Conv2d(cin, cout, 3, 1, 1, bias=False), nn.GroupNorm(1, cout), nn.ReLU()]
    return nets.conv_bn_relu(cin, cout)

class Dec(nn.Module):
    def __init__(self):
        super().__init__()
        blocks = 3 if "up4" in variant else 5
        self.side = 32 // 2**blocks; self.channels = W * 2 ** (blocks - 1)
        self.fc = nn.Linear(IN, self.channels * self.side ** 2)
        layers, cin = [], self.channels
        for b in reversed(range(blocks)):
            cout = W * 2 ** max(b - 1, 0)
            if "wideout" in variant: cout = max(cout, 32)
            layers += [nn.Upsample(scale_factor=2)] + block(cin, cin) + block(cin, cout); cin = cout
        self.features = nn.Sequential(*layers); self.to_rgb = nn.Conv2d(cin, 3, 3, 1, 1)
    def forward(self, code):
        x = self.fc(code)
        if "nofcrelu" not in variant: x = F.relu(x)
        return torch.sigmoid(self.to_rgb(self.features(x.view(-1, self.channels, self.side, self.side))))

dec = Dec()
def T(a): return torch.from_numpy(a.astype(np.float32) / 255).permute(0, 3, 1, 2)
def inp(tgt, cams): return torch.cat([cams, 4 * torch_chroma(tgt)], 1)
opt = torch.optim.Adam(dec.parameters(), 1e-3)
rng = np.random.default_rng(0); V = train.images.shape[1]; t0 = time.time()
for step in range(steps):
    m = rng.integers(train.num_models, size=64); b = rng.integers(V, size=64)
    tgt = T(train.images[m, b]); cams = torch.from_numpy(train.positions[m, b].astype(np.float32))
    loss = ((dec(inp(tgt, cams)) - tgt) ** 2).mean()
    opt.zero_grad(); loss.backward(); opt.step()
    if step % 250 == 0: print(step, round(loss.item(), 5), f"{time.time()-t0:.0f}s", flush=True)
tgt = T(val.images[:, 3]); cams = torch.from_numpy(val.positions[:, 3].astype(np.float32))
truth = tgt.permute(0, 2, 3, 1).numpy(); mask = truth.min(-1) < 0.9; want = chroma(truth, mask)
dec.eval()
with torch.no_grad(): d = dec(inp(tgt, cams))
got = chroma(d.permute(0, 2, 3, 1).numpy(), mask)
r2 = 1 - ((want - got) ** 2).sum(0) / ((want - want.mean(0)) ** 2).sum(0)
print(f"deco {sys.argv[1]} {steps}: val L2 {((d-tgt)**2).mean().item():.4f} chroma R2 {r2.round(3)} {time.time()-t0:.0f}s")
plots.image_grid([[a, b] for a, b in zip(truth[:8], d.permute(0, 2, 3, 1).numpy()[:8])], f"/tmp/s7/deco_{sys.argv[1]}.png")
