#!/usr/bin/env python3
"""PyTorch reference for `cargo bench --bench train`: every burn model the suite trains, as the
burn code builds it at the paper's settings (the public code's PyTorch definitions where it has
them, ref/reference-code-facts.md sections 4.1 to 4.5), trained on CPU at the paper's recipe
(`RunConfig::paper`) on random inputs of each model's shape:

- species (30 x 9; batch 32, AdamW lr 1e-4, weight decay 1e-4, clip 1.0): two dilated causal TCN
  blocks with GroupNorm, block fusion, positional encoding, 4-head self-attention, mean pooling,
  MLP head (4.3);
- direction (30 x 9; batch 64, lr 1e-4, weight decay 1e-4, clip 1.0): 3-layer BiLSTM(64),
  positional encoding, 4-head self-attention, mean pooling, Linear-GroupNorm-ReLU-Dropout-Linear
  (4.4), with plain cross-entropy (the direction recipe's sampler and loss are left out);
- distance (30 x 9; batch 64, lr 1e-3, weight decay 1e-4, clip 1.0, MSE on a target in
  [0.1, 0.65]): input projection, 2-layer BiLSTM(128), positional encoding, 8-head then residual
  4-head self-attention, attention pooling, shared block with a residual projection, 3-layer
  regressor (4.5);
- multi_species (30 x 6 x 9; batch 32, Adam lr 1e-4, no clipping): at each time step two
  dilated causal BatchNorm TCN blocks across the six arrays, two 8-head attention stages over the
  arrays (dropout, residual, LayerNorm), mean over time, positional encoding over the arrays,
  mean over arrays, MLP head (4.1);
- multi_direction (30 x 6 x 9; batch 64, Adam lr 1e-5, no clipping): six independent
  Conv-BatchNorm-ReLU-MaxPool x 2 branches, flatten, Linear(224, 32) each, fused by
  Linear-ReLU-Linear (192 -> 64 -> 4) (4.2);
- mlp (27 static features; batch 32, AdamW lr 1e-3, weight decay 1e-4, clip 1.0): two hidden
  layers of 64 with ReLU and dropout 0.3 (train/src/models/mlp.rs);
- drosophila (30 x 9; batch 32, lr 1e-3, weight decay 1e-4, clip 1.0): a per-channel moving-
  average filter, 64 glomeruli with divisive normalisation averaged over time, an 8x Kenyon-cell
  expansion and a linear readout (train/src/models/drosophila.rs).

The classifiers have 5 classes (species) or 4 (direction bins), with random labels. Each model
trains one untimed warm-up epoch, then the timed ones. Prints one JSON line per model: training
samples per second over the timed epochs.

    python3 benches/train_reference.py --windows 4096 --epochs 3 --threads 2 --models species,mlp

Debian's python3-torch (1.13, CPU, OpenBLAS) is enough; no GPU is used.
"""

import argparse
import json
import math
import time

import torch
from torch import nn


class PositionalEncoding(nn.Module):
    def __init__(self, d, max_len=5000):
        super().__init__()
        pe = torch.zeros(max_len, d)
        pos = torch.arange(0, max_len, dtype=torch.float32).unsqueeze(1)
        div = torch.exp(torch.arange(0, d, 2, dtype=torch.float32) * (-math.log(10000.0) / d))
        pe[:, 0::2] = torch.sin(pos * div)
        pe[:, 1::2] = torch.cos(pos * div)
        self.register_buffer("pe", pe)

    def forward(self, x):  # (B, L, d)
        return x + self.pe[: x.size(1)].unsqueeze(0)


def group_norm(c):
    return nn.GroupNorm(1, c)


class TemporalBlock(nn.Module):
    """Two dilated convolutions with a norm (GroupNorm(1) unless told), ReLU and dropout, each
    padded (k-1)*d on both sides, the result cut to its first L steps (causal, as the public code
    does); a residual."""

    def __init__(self, cin, cout, k, d, dropout, norm=group_norm):
        super().__init__()
        pad = (k - 1) * d
        self.conv1 = nn.Conv1d(cin, cout, k, padding=pad, dilation=d)
        self.norm1 = norm(cout)
        self.conv2 = nn.Conv1d(cout, cout, k, padding=pad, dilation=d)
        self.norm2 = norm(cout)
        self.drop = nn.Dropout(dropout)
        self.down = nn.Conv1d(cin, cout, 1) if cin != cout else None

    def forward(self, x):  # (B, C, L)
        length = x.size(2)
        out = self.drop(torch.relu(self.norm1(self.conv1(x))))
        out = self.drop(torch.relu(self.norm2(self.conv2(out))))[:, :, :length]
        res = x if self.down is None else self.down(x)
        return torch.relu(out + res)


class Species(nn.Module):
    def __init__(self, channels=9, hidden=64, classes=5):
        super().__init__()
        self.tcn1 = TemporalBlock(channels, hidden, 5, 1, 0.3)
        self.tcn2 = TemporalBlock(hidden, hidden, 5, 2, 0.3)
        self.pe = PositionalEncoding(hidden)
        self.pe_drop = nn.Dropout(0.1)
        self.attn = nn.MultiheadAttention(hidden, 4, dropout=0.0, batch_first=True)
        self.head = nn.Sequential(
            nn.Linear(hidden, hidden), nn.ReLU(), nn.Dropout(0.3), nn.Linear(hidden, classes)
        )

    def forward(self, x):  # (B, 30, 9)
        x = x.transpose(1, 2)
        out1 = self.tcn1(x)
        out2 = self.tcn2(out1)
        h = (out1 + out2).transpose(1, 2)
        h = self.pe_drop(self.pe(h))
        h, _ = self.attn(h, h, h, need_weights=False)
        return self.head(h.mean(dim=1))


class Direction(nn.Module):
    def __init__(self, channels=9, hidden=64, layers=3, bins=4):
        super().__init__()
        self.lstm = nn.LSTM(
            channels, hidden, layers, batch_first=True, bidirectional=True, dropout=0.4
        )
        d = 2 * hidden
        self.pe = PositionalEncoding(d)
        self.drop = nn.Dropout(0.4)
        self.attn = nn.MultiheadAttention(d, 4, dropout=0.4, batch_first=True)
        self.head = nn.Sequential(
            nn.Linear(d, 64), nn.GroupNorm(1, 64), nn.ReLU(), nn.Dropout(0.4), nn.Linear(64, bins)
        )

    def forward(self, x):
        h, _ = self.lstm(x)
        h = self.drop(self.pe(h))
        h, _ = self.attn(h, h, h, need_weights=False)
        return self.head(h.mean(dim=1))


class Distance(nn.Module):
    def __init__(
        self, channels=9, hidden=128, layers=2, dropout=0.2, input_dropout=0.1, heads=(8, 4)
    ):
        super().__init__()
        h, w = hidden, 2 * hidden
        self.project = nn.Sequential(
            nn.Linear(channels, 2 * channels),
            nn.ReLU(),
            nn.Dropout(input_dropout),
            nn.Linear(2 * channels, channels),
        )
        self.lstm = nn.LSTM(
            channels, h, layers, batch_first=True, bidirectional=True, dropout=dropout
        )
        self.pe = PositionalEncoding(w)
        self.drop = nn.Dropout(dropout)
        self.attn1 = nn.MultiheadAttention(w, heads[0], dropout=dropout, batch_first=True)
        self.attn2 = nn.MultiheadAttention(w, heads[1], dropout=dropout, batch_first=True)
        self.pool = nn.Sequential(nn.Linear(w, h), nn.ReLU(), nn.Linear(h, 1))
        self.shared = nn.Sequential(
            nn.Linear(w, w), nn.GroupNorm(1, w), nn.ReLU(), nn.Dropout(dropout),
            nn.Linear(w, h), nn.GroupNorm(1, h), nn.ReLU(), nn.Dropout(dropout),
        )
        self.residual = nn.Linear(w, h)
        self.regressor = nn.Sequential(
            nn.Linear(h, h), nn.ReLU(), nn.Dropout(dropout),
            nn.Linear(h, h // 2), nn.ReLU(), nn.Dropout(dropout),
            nn.Linear(h // 2, 1),
        )

    def forward(self, x):  # (B, 30, 9) -> (B,)
        h, _ = self.lstm(self.project(x))
        h = self.drop(self.pe(h))
        a1, _ = self.attn1(h, h, h, need_weights=False)
        a2, _ = self.attn2(a1, a1, a1, need_weights=False)
        h = a2 + a1
        weights = torch.softmax(self.pool(h), dim=1)  # (B, L, 1): attention pooling over time
        pooled = (h * weights).sum(dim=1)
        y = self.shared(pooled) + self.residual(pooled)
        return self.regressor(y).squeeze(1)


class ArrayAttention(nn.Module):
    """Self-attention over the arrays, dropout on its output, the residual, LayerNorm."""

    def __init__(self, width, heads, dropout):
        super().__init__()
        self.attn = nn.MultiheadAttention(width, heads, dropout=dropout, batch_first=True)
        self.drop = nn.Dropout(dropout)
        self.norm = nn.LayerNorm(width)

    def forward(self, x):  # (N, arrays, width)
        a, _ = self.attn(x, x, x, need_weights=False)
        return self.norm(x + self.drop(a))


class MultiSpecies(nn.Module):
    def __init__(self, channels=9, hidden=64, classes=5, heads=8):
        super().__init__()
        self.block1 = TemporalBlock(channels, hidden, 5, 1, 0.3, norm=nn.BatchNorm1d)
        self.block2 = TemporalBlock(hidden, hidden, 5, 2, 0.3, norm=nn.BatchNorm1d)
        self.attn1 = ArrayAttention(hidden, heads, 0.1)
        self.attn2 = ArrayAttention(hidden, heads, 0.1)
        self.pe = PositionalEncoding(hidden)
        self.head = nn.Sequential(
            nn.Linear(hidden, hidden), nn.ReLU(), nn.Dropout(0.3), nn.Linear(hidden, classes)
        )

    def forward(self, x):  # (B, 30, 6, 9)
        b, steps, arrays, channels = x.shape
        # Every (window, time step) is one sequence over the arrays.
        h = x.reshape(b * steps, arrays, channels).transpose(1, 2)
        h = self.block2(self.block1(h)).transpose(1, 2)
        h = self.attn2(self.attn1(h))
        h = h.reshape(b, steps, arrays, -1).mean(dim=1)
        return self.head(self.pe(h).mean(dim=1))


class Branch(nn.Module):
    def __init__(self, channels=9, width=32, steps=30):
        super().__init__()
        first = max(width // 2, 1)
        self.net = nn.Sequential(
            nn.Conv1d(channels, first, 3, padding=1), nn.BatchNorm1d(first), nn.ReLU(),
            nn.MaxPool1d(2),
            nn.Conv1d(first, width, 3, padding=1), nn.BatchNorm1d(width), nn.ReLU(),
            nn.MaxPool1d(2),
            nn.Flatten(),
            nn.Linear(width * (steps // 2 // 2), width),
        )

    def forward(self, x):  # (B, C, L)
        return self.net(x)


class MultiDirection(nn.Module):
    def __init__(self, arrays=6, width=32, fusion=64, bins=4):
        super().__init__()
        self.branches = nn.ModuleList(Branch(width=width) for _ in range(arrays))
        self.fusion = nn.Sequential(
            nn.Linear(arrays * width, fusion), nn.ReLU(), nn.Linear(fusion, bins)
        )

    def forward(self, x):  # (B, 30, 6, 9)
        parts = [br(x[:, :, i, :].transpose(1, 2)) for i, br in enumerate(self.branches)]
        return self.fusion(torch.cat(parts, dim=1))


class Mlp(nn.Module):
    def __init__(self, features=27, hidden=64, classes=5):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(features, hidden), nn.ReLU(), nn.Dropout(0.3),
            nn.Linear(hidden, hidden), nn.ReLU(), nn.Dropout(0.3),
            nn.Linear(hidden, classes),
        )

    def forward(self, x):  # (B, 27)
        return self.net(x)


class Drosophila(nn.Module):
    def __init__(self, channels=9, glomeruli=64, classes=5, expansion=8, taps=5):
        super().__init__()
        self.denoise = nn.Conv1d(
            channels, channels, taps, padding=taps // 2, groups=channels, bias=False
        )
        nn.init.constant_(self.denoise.weight, 1.0 / taps)  # a moving average to start
        self.glomeruli = nn.Linear(channels, glomeruli)
        self.kenyon = nn.Linear(glomeruli, expansion * glomeruli)
        self.drop = nn.Dropout(0.3)
        self.out = nn.Linear(expansion * glomeruli, classes)

    def forward(self, x):  # (B, 30, 9)
        smooth = self.denoise(x.transpose(1, 2)).transpose(1, 2)
        pn = torch.relu(self.glomeruli(smooth))
        # Divisive normalisation across the glomeruli, then the mean over the steps.
        pooled = (pn / (1.0 + pn.mean(dim=2, keepdim=True))).mean(dim=1)
        return self.out(self.drop(torch.relu(self.kenyon(pooled))))


# Where the recipe differs from FitConfig::default (weight decay 1e-4, clipping at 1.0): the
# multi-array models train as the reference's task 1 did, Adam without clipping.
ADAM = {"weight_decay": 0.0, "clip": None}

# name: (model, input shape of one sample, classes (None: regression), batch, lr, the rest).
MODELS = {
    "species": (Species, (30, 9), 5, 32, 1e-4, {}),
    "direction": (Direction, (30, 9), 4, 64, 1e-4, {}),
    "distance": (Distance, (30, 9), None, 64, 1e-3, {}),
    "multi_species": (MultiSpecies, (30, 6, 9), 5, 32, 1e-4, ADAM),
    "multi_direction": (MultiDirection, (30, 6, 9), 4, 64, 1e-5, ADAM),
    "mlp": (Mlp, (27,), 5, 32, 1e-3, {}),
    "drosophila": (Drosophila, (30, 9), 5, 32, 1e-3, {}),
}


def bench(name, model, shape, classes, batch, windows, epochs, lr, weight_decay=1e-4, clip=1.0):
    """Trains `model` on `windows` random inputs of `shape` with random labels below `classes`
    (cross-entropy) or, for `classes=None`, random targets in [0.1, 0.65] (MSE); AdamW, and
    clip_grad_norm_(clip) unless `clip` is None."""
    g = torch.Generator().manual_seed(860)
    x = torch.randn(windows, *shape, generator=g)
    if classes is None:
        y = 0.1 + 0.55 * torch.rand(windows, generator=g)
        loss_fn = nn.MSELoss()
    else:
        y = torch.randint(0, classes, (windows,), generator=g)
        loss_fn = nn.CrossEntropyLoss()
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay)
    model.train()

    def epoch():
        perm = torch.randperm(windows, generator=g)
        for i in range(0, windows, batch):
            idx = perm[i : i + batch]
            opt.zero_grad()
            loss = loss_fn(model(x[idx]), y[idx])
            loss.backward()
            if clip is not None:
                torch.nn.utils.clip_grad_norm_(model.parameters(), clip)
            opt.step()

    epoch()  # warm-up, not timed
    start = time.perf_counter()
    for _ in range(epochs):
        epoch()
    seconds = time.perf_counter() - start
    return {
        "model": name,
        "framework": f"pytorch {torch.__version__}",
        "threads": torch.get_num_threads(),
        "batch": batch,
        "windows": windows,
        "epochs": epochs,
        "seconds": seconds,
        "samples_per_s": windows * epochs / seconds,
    }


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--windows", type=int, default=4096)
    p.add_argument("--epochs", type=int, default=3)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--models", default=",".join(MODELS))
    a = p.parse_args()
    names = [n.strip() for n in a.models.split(",")]
    unknown = [n for n in names if n not in MODELS]
    if unknown:
        raise SystemExit(f"unknown model {unknown[0]!r}: use some of {', '.join(MODELS)}")
    torch.set_num_threads(a.threads)
    torch.manual_seed(860)
    for name in names:
        make, shape, classes, batch, lr, recipe = MODELS[name]
        r = bench(name, make(), shape, classes, batch, a.windows, a.epochs, lr, **recipe)
        print(json.dumps(r), flush=True)


if __name__ == "__main__":
    main()
