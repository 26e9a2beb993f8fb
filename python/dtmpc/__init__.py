"""dtmpc — Dynamic Tube MPC and Adaptive DTMPC from Python.

The same Rust code the `harness` command line and the firmware run: plan a scenario and
certify its tube (SPEC §3–§5), fly a plan closed loop with the firmware core in f32 or f64
(§2, §3), run Monte Carlo campaigns, identify parameters by set membership (§6), and run
ADTMPC host in the loop over a faulty link (§7). Arrays come back as NumPy float64 arrays,
one row per grid point or logged period and one column per output (or parameter).

    import dtmpc
    sc = dtmpc.load_scenario("scenarios/collision-dtmpc.toml")
    p = dtmpc.plan(sc)
    f = dtmpc.fly(sc, p, float="f32", disturbance="sign-of-s", seed=3)
    assert f.violations == 0
"""

from __future__ import annotations

import sys
from typing import Any, Callable, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

from ._core import (
    DtmpcError,
    Flight,
    Plan,
    Scenario,
    ScenarioError,
    fly,
    hil,
    load_scenario,
    plan,
    scenario_from_dict,
    scenario_from_toml,
)
from ._core import montecarlo as _montecarlo
from ._core import smid as _smid

__all__ = [
    "DtmpcError",
    "Flight",
    "Plan",
    "Scenario",
    "ScenarioError",
    "fly",
    "hil",
    "load_scenario",
    "montecarlo",
    "plan",
    "scenario_from_dict",
    "scenario_from_toml",
    "smid",
]


def _text_bar(stream: Any = None, width: int = 30) -> Callable[[int, int], None]:
    """A progress bar on `stream` (stderr by default; a notebook shows it in place)."""
    out = stream if stream is not None else sys.stderr

    def show(done: int, total: int) -> None:
        filled = width * done // max(total, 1)
        out.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} runs")
        if done >= total:
            out.write("\n")
        out.flush()

    return show


def montecarlo(
    model: str = "drag3d",
    runs: int = 100,
    seed: int = 1,
    float: str = "f32",
    progress: Union[bool, Callable[[int, int], None]] = True,
) -> dict[str, Any]:
    """A Monte Carlo campaign of `runs` random scenarios of a shipped model ("drag3d" or
    "wing-rock"): random true θ in Θ, admissible disturbances (a third adversarial), random
    initial errors inside the tube; the tube is checked on the fine grid (SPEC §3) and SMID's
    soundness (SPEC §6) in every run. `progress` is True (a text bar on stderr), False, or a
    callable `progress(done, runs)`. Returns the summary (`harness montecarlo --json`)."""
    callback = _text_bar() if progress is True else (progress or None)
    return _montecarlo(model, runs, seed, float, callback)


def smid(
    model: str,
    y: npt.ArrayLike,
    ydot: npt.ArrayLike,
    u: npt.ArrayLike,
    accel: npt.ArrayLike,
    theta_lo: npt.ArrayLike,
    theta_hi: npt.ArrayLike,
    disturbance_bound: npt.ArrayLike,
    noise_bound: npt.ArrayLike,
    update_every: int = 1,
    float: str = "f64",
    gravity: Optional[Sequence[float]] = None,
) -> dict[str, Any]:
    """Set-membership identification (SPEC §6) on samples of shape (n, m) — e.g. a flight's
    `Flight.samples` — for "drag3d" (m = 3, p = 1; `gravity`, default [0, 0, -9.81]) or
    "wing_rock" (m = 1, p = 4), from the prior box [theta_lo, theta_hi] with disturbance
    bound D and noise bound N per output; an update after every `update_every` samples.
    Returns {"theta_lo": (k+1, p), "theta_hi": (k+1, p), "sample": (k+1,), "status": [k]}:
    the prior, then the box after each update and the last sample it saw. Any array-like
    is accepted (converted to float64)."""

    def array(name: str, a: npt.ArrayLike, ndim: int) -> np.ndarray:
        out = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
        if out.ndim != ndim:
            shape = "(n, m)" if ndim == 2 else "(k,)"
            raise ValueError(f"{name} must have shape {shape}, not {out.shape}")
        return out

    g = None if gravity is None else [np.float64(v) for v in gravity]
    return _smid(
        model,
        array("y", y, 2),
        array("ydot", ydot, 2),
        array("u", u, 2),
        array("accel", accel, 2),
        array("theta_lo", theta_lo, 1),
        array("theta_hi", theta_hi, 1),
        array("disturbance_bound", disturbance_bound, 1),
        array("noise_bound", noise_bound, 1),
        update_every,
        float,
        g,
    )
