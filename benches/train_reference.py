#!/usr/bin/env python3
"""PyTorch reference for `cargo bench --bench train`: the paper's single-array species model
(two dilated causal TCN blocks with GroupNorm, block fusion, positional encoding, 4-head
self-attention, mean pooling, MLP head) and direction model (3-layer BiLSTM(64), positional
encoding, 4-head self-attention, mean pooling, Linear-GroupNorm-ReLU-Dropout-Linear), as the
public code builds them (ref/reference-code-facts.md sections 4.3 and 4.4), trained on CPU with
AdamW at the paper's batch sizes on random windows of the same shape.

Prints one JSON line per model: training samples per second over the timed epochs.

    python3 benches/train_reference.py --windows 4096 --epochs 3 --threads 2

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


class TemporalBlock(nn.Module):
    """Two dilated convolutions with GroupNorm(1), ReLU and dropout, each padded (k-1)*d on both
    sides, the result cut to its first L steps (causal, as the public code does); a residual."""

    def __init__(self, cin, cout, k, d, dropout):
        super().__init__()
        pad = (k - 1) * d
        self.conv1 = nn.Conv1d(cin, cout, k, padding=pad, dilation=d)
        self.norm1 = nn.GroupNorm(1, cout)
        self.conv2 = nn.Conv1d(cout, cout, k, padding=pad, dilation=d)
        self.norm2 = nn.GroupNorm(1, cout)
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


def bench(name, model, classes, batch, windows, epochs, lr):
    g = torch.Generator().manual_seed(860)
    x = torch.randn(windows, 30, 9, generator=g)
    y = torch.randint(0, classes, (windows,), generator=g)
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-4)
    loss_fn = nn.CrossEntropyLoss()
    model.train()

    def epoch():
        perm = torch.randperm(windows, generator=g)
        for i in range(0, windows, batch):
            idx = perm[i : i + batch]
            opt.zero_grad()
            loss = loss_fn(model(x[idx]), y[idx])
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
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
    p.add_argument("--models", default="species,direction")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(860)
    for name in a.models.split(","):
        if name == "species":
            r = bench(name, Species(), 5, 32, a.windows, a.epochs, 1e-4)
        elif name == "direction":
            r = bench(name, Direction(), 4, 64, a.windows, a.epochs, 1e-4)
        else:
            raise SystemExit(f"unknown model {name!r}: use species, direction")
        print(json.dumps(r), flush=True)


if __name__ == "__main__":
    main()
