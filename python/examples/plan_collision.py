"""Plan the collision scenario and draw its top view with the certified tube.

    python python/examples/plan_collision.py [--out DIR]

Plans `scenarios/collision-dtmpc.toml` (SPEC §5, Problem 6), then draws the nominal path,
the tube `Ω` around it (the largest certified `Ω` of each interval, in x and y) and the
obstacles; writes `collision-top-view.png` into DIR (default `out/python`)."""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402

import dtmpc  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def main() -> None:
    args = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args.add_argument("--out", type=Path, default=ROOT / "out" / "python")
    out = args.parse_args().out
    out.mkdir(parents=True, exist_ok=True)

    sc = dtmpc.load_scenario(ROOT / "scenarios" / "collision-dtmpc.toml")
    p = dtmpc.plan(sc)
    print(f"{sc.name}: {p.status['kind']}, certified {p.certified}, cost {p.cost:.4f}, "
          f"{p.scp_iterations} SCP iterations")
    for name, margin in p.margins:
        print(f"  margin {name}: {margin:.4f}")

    fig, ax = plt.subplots(figsize=(5, 8))
    for o in sc.tables["collision"]["obstacles"]:
        ax.add_patch(Circle(o["center"][:2], o["radius"], color="0.6"))
    x, y = p.y[:, 0], p.y[:, 1]
    # The tube: a box of half-widths Ω_x, Ω_y around every knot (the interval's largest).
    for k in range(len(p.t)):
        wx, wy = p.omega_max[k, 0], p.omega_max[k, 1]
        ax.add_patch(Rectangle((x[k] - wx, y[k] - wy), 2 * wx, 2 * wy,
                                   color="tab:blue", alpha=0.15, lw=0))
    sc_ = ax.scatter(x, y, c=np.mean(p.alpha[:, :2], axis=1), cmap="viridis", s=12, zorder=3)
    ax.plot(x, y, color="k", lw=0.8)
    fig.colorbar(sc_, ax=ax, label="planar bandwidth α")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{sc.name}: nominal path and certified tube Ω")
    path = out / "collision-top-view.png"
    fig.savefig(path, dpi=120, bbox_inches="tight")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
