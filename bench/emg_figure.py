"""A figure like the seed's Fig 2.12 / 2.15: the raw EMG with the stimulus
artefact, the signal after the hardware suppressor, and the M-wave the gating
detects in its window, for a few pulses at 22 Hz.

    python bench/emg_figure.py --out docs/figures/emg-gating.png"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from control.emg_gating import GatingSettings, features, window
from sim.plant.base import PulseTrain
from sim.plant.emg import EmgGenerator, PulseDrive
from sim.plant.giat import GiatMizrahiPlant

FS = 10_000.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("docs/figures/emg-gating.png"))
    args = parser.parse_args()
    train = PulseTrain.train(0, 2.0, 22, 150, 300)
    res = GiatMizrahiPlant().simulate(train, train.t_s)
    drive = PulseDrive.from_plant(train, res)
    rec = EmgGenerator(seed=2).synthesize(drive, 0.0, int(2.0 * FS))
    s = GatingSettings()
    k0 = 30
    t = rec.t_s * 1000
    span = (t >= train.t_s[k0] * 1000 - 2) & (t <= train.t_s[k0 + 3] * 1000 + 2)
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    axes[0].plot(t[span], rec.raw_mv[span] / 1000, lw=0.8)
    axes[0].set(ylabel="raw EMG (V)", title="stimulus artefact (~1000x the M-wave)")
    axes[1].plot(t[span], rec.suppressed_mv[span], lw=0.8)
    axes[1].set(
        ylabel="after suppressor (mV)",
        title="hardware suppressor: 1 ms blank, ~3 mV residual tail, M-wave",
    )
    for k in range(k0, k0 + 3):
        tk, nxt = float(train.t_s[k]), float(train.t_s[k + 1])
        w = features(rec.suppressed_mv, FS, 0.0, 1, tk, nxt, s)
        start, end = window(tk, nxt, s)
        sel = (t >= (tk * 1000 + s.exclude_ms)) & (t < end * 1000)
        axes[2].plot(t[sel], rec.suppressed_mv[sel], lw=0.9, color="C2")
        axes[2].axvspan(start * 1000, end * 1000, color="C1", alpha=0.08)
        axes[2].text(
            tk * 1000 + w.latency_ms,
            2.4,
            f"PTP {w.ptp_mv:.2f} mV\n(true {rec.truth.ptp_mv[k]:.2f})",
            fontsize=8,
        )
    axes[2].set(
        ylabel="gated M-wave (mV)",
        xlabel="device time (ms)",
        title="measuring window (shaded), features from 3 ms after onset",
    )
    axes[2].set_ylim(-3, 3.5)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
