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
from typing import Any, Callable, Union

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
    smid,
)
from ._core import montecarlo as _montecarlo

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
