"""Show the parameter box shrinking: set-membership identification of the drag coefficient.

    python python/examples/smid_box.py [--out DIR]

Flies `scenarios/collision-dtmpc.toml` with accelerometer noise `N = D/2`, then runs SMID
(SPEC §6) on the flight's samples — the state and measured acceleration at each control
instant, the command held since the previous one — and plots the `C_d` box against the
truth; writes `smid-box.png`."""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import dtmpc  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def main() -> None:
    args = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args.add_argument("--out", type=Path, default=ROOT / "out" / "python")
    out = args.parse_args().out
    out.mkdir(parents=True, exist_ok=True)

    sc = dtmpc.load_scenario(ROOT / "scenarios" / "collision-dtmpc.toml")
    c = sc.tables["collision"]
    f = dtmpc.fly(sc, dtmpc.plan(sc), noise_over_d=0.5, seed=2, every_period=True)
    d = c["disturbance_bound"]
    s = f.samples  # the state and acceleration at t_k, the command held since t_k-1
    h = dtmpc.smid(
        "drag3d", s["y"], s["ydot"], s["u"], s["accel"],
        theta_lo=np.array([c["cd_lo"]]), theta_hi=np.array([c["cd_hi"]]),
        disturbance_bound=np.full(3, d), noise_bound=np.full(3, 0.5 * d),
        update_every=10, gravity=c["gravity"],
    )
    t = np.where(h["sample"] < 0, 0.0, f.t[1:][np.maximum(h["sample"], 0)])
    lo, hi = h["theta_lo"][:, 0], h["theta_hi"][:, 0]
    assert sc.truth is not None, "the scenario has a [truth] table"
    truth = sc.truth[0]
    assert np.all(lo <= truth) and np.all(truth <= hi), "SMID excluded the truth"
    print(f"C_d box [{lo[0]:.3f}, {hi[0]:.3f}] -> [{lo[-1]:.5f}, {hi[-1]:.5f}] "
          f"after {len(h['status'])} updates (truth {truth})")

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    top.fill_between(t, lo, hi, step="post", alpha=0.3, label="SMID box")
    top.step(t, lo, where="post", lw=0.8)
    top.step(t, hi, where="post", lw=0.8)
    top.axhline(truth, color="k", ls="--", label="true C_d")
    top.set_ylabel("C_d")
    top.legend(loc="upper right")
    top.set_title("Set-membership identification: the box shrinks, the truth stays inside")
    bottom.semilogy(t, hi - lo, drawstyle="steps-post")
    bottom.set_ylabel("box width")
    bottom.set_xlabel("t (s)")
    path = out / "smid-box.png"
    fig.savefig(path, dpi=120, bbox_inches="tight")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
