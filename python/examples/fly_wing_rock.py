"""Fly the wing-rock plan closed loop and plot Φ, Ω and the error.

    python python/examples/fly_wing_rock.py [--out DIR] [--float f32|f64]

Plans `scenarios/wing-rock-dtmpc.toml` (SPEC §5, Problem 7), flies it with the firmware
core against the adversarial disturbance `d = D·sign(s)` (SPEC §2, §3), and plots `|s|`
under `Φ` and the tracking error `|y − y*|` under `Ω`; writes `wing-rock-flight.png`."""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import dtmpc  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
DEG = np.pi / 180


def main() -> None:
    args = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args.add_argument("--out", type=Path, default=ROOT / "out" / "python")
    args.add_argument("--float", choices=["f32", "f64"], default="f32")
    a = args.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)

    sc = dtmpc.load_scenario(ROOT / "scenarios" / "wing-rock-dtmpc.toml")
    p = dtmpc.plan(sc)
    f = dtmpc.fly(sc, p, float=a.float, disturbance="sign-of-s", seed=1)
    s = f.summary
    print(f"{sc.name} in {a.float}: violations {f.violations}, "
          f"max |s|/Φ {s['max_s_over_phi']:.3f}, max |e|/Ω {s['max_err_over_omega']:.3f}")

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    top.plot(f.t, f.phi[:, 0] / DEG, label="Φ (certified boundary layer)")
    top.plot(f.t, np.abs(f.s[:, 0]) / DEG, label="|s|", lw=0.8)
    top.set_ylabel("deg/s")
    top.legend(loc="upper right")
    bottom.plot(f.t, f.omega[:, 0] / DEG, label="Ω (tracking-error bound)")
    bottom.plot(f.t, np.abs(f.y[:, 0] - f.yref[:, 0]) / DEG, label="|y − y*|", lw=0.8)
    bottom.plot(p.t, p.omega[:, 0] / DEG, "k:", label="planned Ω", lw=0.8)
    bottom.set_ylabel("deg")
    bottom.set_xlabel("t (s)")
    bottom.legend(loc="upper right")
    top.set_title(f"{sc.name}: flown with d = D·sign(s), firmware in {a.float}")
    path = a.out / "wing-rock-flight.png"
    fig.savefig(path, dpi=120, bbox_inches="tight")
    print(f"wrote {path}")
    if f.violations:
        raise SystemExit("the tube was left")


if __name__ == "__main__":
    main()
