"""Type stubs of the extension module `dtmpc._core` (re-exported by `dtmpc`; `dtmpc.montecarlo`
and `dtmpc.smid` are thin wrappers with friendlier defaults, typed in `dtmpc/__init__.py`).

Errors: `ScenarioError` (a `ValueError`) for a scenario the loader rejects; `DtmpcError` for a
request the core refuses (an uncertified plan to fly, a truth outside the box, link
conditions out of range, a node that never took a plan); a plain `ValueError` for a bad
argument value (a float name other than "f32"/"f64", an unknown disturbance or model name,
mismatched array shapes); `TypeError` for an argument of the wrong type; `OverflowError`
for a negative count or seed. Messages are the Rust ones, naming the field."""

from __future__ import annotations

import os
from typing import Any, Callable, Mapping, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

class DtmpcError(Exception):
    """The DTMPC core refused a request (its message names the reason)."""

class ScenarioError(ValueError):
    """A scenario was rejected; `str(e)` is "file: `key`: reason"."""

    file: str
    """The file, or the name given to `scenario_from_toml` / `scenario_from_dict`."""
    key: str
    """The dotted key of the offending value ("wing_rock.lambda", also for a value of the
    wrong type); for an unknown or missing field, the table's path ("wing_rock"), the field
    being named in `reason`; empty for a TOML syntax error and for a missing `[truth]`
    table (which `fly` and `hil` need)."""
    reason: str

class Scenario:
    """A validated scenario (`[wing_rock]` or `[collision]`, `[flight]`, `[truth]`)."""

    @property
    def name(self) -> str: ...
    @property
    def problem(self) -> str:
        """"collision" or "wing_rock"."""
    @property
    def truth(self) -> Optional[list[float]]:
        """The simulated truth θ* (`[truth].theta`)."""
    @property
    def tables(self) -> dict[str, Any]:
        """The file's tables (`extends` resolved, defaults filled in) as a **new** dict on each
        access: bind it (`t = sc.tables`), change it (`t["collision"]["cd_hi"] = 0.3`) and read
        it back with `scenario_from_dict(t)`. Scalars keep the file's units and shapes (D is a
        scalar per table; the drag model's `gravity` and `C_d` box and the wing-rock
        coefficient box are the shipped model families' parameters)."""

class Plan:
    """A planned scenario: `harness plan`'s summary.json and plan.csv as Python values.

    Arrays have shape (n,) for `t` and (n, m) otherwise: n grid points, m outputs. A plan
    without a certified tube (not `certified`) has NaN in `phi`, `omega`, `phi_max` and
    `omega_max`, as plan.csv does."""

    @property
    def summary(self) -> dict[str, Any]: ...
    @property
    def status(self) -> dict[str, Any]:
        """{"kind": "solved"}, {"kind": "iteration_limit"}, {"kind": "infeasible", "binding": str},
        {"kind": "certification_failed", "constraint": str, "by": float},
        {"kind": "solver_error", "message": str}."""
    @property
    def certified(self) -> bool:
        """Usable and certified (SPEC §4: flown, it keeps every constraint)."""
    @property
    def margins(self) -> list[tuple[str, float]]:
        """Each constraint family's worst margin (limit − value; ≥ 0 holds)."""
    @property
    def cost(self) -> float: ...
    @property
    def scp_iterations(self) -> int: ...
    @property
    def solve_ms(self) -> float: ...
    @property
    def t(self) -> FloatArray: ...
    @property
    def y(self) -> FloatArray: ...
    @property
    def ydot(self) -> FloatArray: ...
    @property
    def yddot(self) -> FloatArray: ...
    @property
    def u(self) -> FloatArray:
        """Feedforward u* (nominal model)."""
    @property
    def alpha(self) -> FloatArray:
        """Bandwidth α (SPEC §3)."""
    @property
    def phi(self) -> FloatArray:
        """Certified Φ at the grid points (SPEC §3)."""
    @property
    def omega(self) -> FloatArray:
        """Certified Ω at the grid points (SPEC §3)."""
    @property
    def phi_max(self) -> FloatArray:
        """(n, m): row k the largest certified Φ on [t_k, t_k+1] (what the certificate checks);
        the last row is Φ at the last point."""
    @property
    def omega_max(self) -> FloatArray:
        """(n, m): row k the largest certified Ω on [t_k, t_k+1]; the last row is the last Ω."""

class Flight:
    """One closed-loop flight. Arrays: (n,) for `t`, (n, m) per output, (n, p) per parameter.

    Rows are control periods k at t_k = k·h (h = 2 ms for the drag model, the scenario's
    `certify_dt` for wing rock — 1 ms in the shipped files; the last period ends at the plan's
    horizon, so t stops one period short of it):
    every period with `fly(..., every_period=True)`, otherwise every 5th (drag) or 10th
    (wing rock). The tube is checked after each of the 4 RK4 sub-steps of every period
    (`summary["fine_points"]`), so `violations` covers more than the logged rows. The
    flight runs the node's SMID on its schedule and the controller adapts to its box:
    `theta_lo`/`theta_hi` are that box, `summary["theta_lo0"]` its prior."""

    @property
    def summary(self) -> dict[str, Any]: ...
    @property
    def violations(self) -> int:
        """Fine-grid tube violations (0 when the guarantee holds, SPEC §3)."""
    @property
    def t(self) -> FloatArray: ...
    @property
    def y(self) -> FloatArray: ...
    @property
    def ydot(self) -> FloatArray: ...
    @property
    def yref(self) -> FloatArray: ...
    @property
    def ydotref(self) -> FloatArray: ...
    @property
    def u(self) -> FloatArray: ...
    @property
    def s(self) -> FloatArray:
        """The sliding variable s = ė + λe (SPEC §2)."""
    @property
    def phi(self) -> FloatArray: ...
    @property
    def omega(self) -> FloatArray: ...
    @property
    def alpha(self) -> FloatArray: ...
    @property
    def d(self) -> FloatArray: ...
    @property
    def accel(self) -> FloatArray:
        """The accelerometer's reading at t (with the previous period's command; what SMID got)."""
    @property
    def samples(self) -> dict[str, FloatArray]:
        """Identification samples (SPEC §6) of every period, for `smid`: {"y", "ydot", "u",
        "accel"} of shape (n − 1, m), the state and measured acceleration at t_k with the
        command held since t_{k−1} (the flight's own SMID took every 5th (drag) or 10th
        (wing rock) of them). Needs `fly(..., every_period=True)`; raises DtmpcError
        otherwise."""
    @property
    def theta_lo(self) -> FloatArray: ...
    @property
    def theta_hi(self) -> FloatArray: ...

def load_scenario(path: Union[str, os.PathLike[str]]) -> Scenario: ...
def scenario_from_toml(text: str, name: str = "<string>") -> Scenario: ...
def scenario_from_dict(tables: dict[str, Any], name: str = "<dict>") -> Scenario:
    """A scenario from a dict of the file's tables (a `dict`, e.g. `Scenario.tables`);
    floats read back exactly."""
def plan(scenario: Scenario) -> Plan:
    """Plan and certify (SPEC §3–§5, §7). An uncertified plan is returned, not raised."""

def fly(
    scenario: Scenario,
    plan: Plan,
    float: str = "f32",
    disturbance: Union[None, str, Mapping[str, Any]] = None,
    noise_over_d: float = 0.0,
    seed: int = 0,
    truth: Optional[Sequence[float]] = None,
    every_period: bool = False,
) -> Flight:
    """One closed-loop flight with the firmware core in `float` ("f32" or "f64") against the
    true plant `truth` (default: the scenario's `[truth]`; it must lie in the scenario's box).

    `disturbance` (each output its own realisation, |d_i| ≤ D of the scenario): a name with
    default parameters, or a dict with `kind` and every field of that kind (unknown fields
    are refused):
      "zero"                                     {"kind": "zero"}
      "constant"  (a fixed c·D, c drawn from the seed)  {"kind": "constant"}
      "sinusoid"  (None, the default: 0.5 Hz)    {"kind": "sinusoid", "frequency_hz": f}
      "uniform"   (held 0.05 s)                  {"kind": "uniform_random", "hold_s": s}
      "white-noise" (held 0.05 s, σ = 0.5·D)     {"kind": "white_noise", "hold_s": s, "sigma": σ/D}
      "bang-bang" (±D, mean switch 0.5 s)        {"kind": "bang_bang", "mean_switch_s": s}
      "sign-of-s" (the adversary D·sign(s))      {"kind": "sign_of_s"}
    The dict's `kind` names are accepted as names too; a parameter that is not finite, or a
    hold or switch time ≤ 0, is refused (ValueError). The plan must be one planned for this
    very scenario (DtmpcError otherwise).

    `noise_over_d`: accelerometer noise, uniform in ±N with N = noise_over_d·D per output, in
    D's units; it corrupts the acceleration samples SMID gets (pass N to `smid` as
    `noise_bound`). `seed` draws the disturbance and the noise."""

def montecarlo(
    model: str = "drag3d",
    runs: int = 100,
    seed: int = 1,
    float: str = "f32",
    progress: Optional[Callable[[int, int], Any]] = None,
) -> dict[str, Any]:
    """The raw campaign: `progress(done, runs)` about ten times a second, none by default.
    `dtmpc.montecarlo` wraps it with `progress=True` (a text bar on stderr). Ctrl-C, or an
    exception raised by `progress`, stops the campaign (runs not yet started are skipped)
    and is raised."""
def smid(
    model: str,
    y: FloatArray,
    ydot: FloatArray,
    u: FloatArray,
    accel: FloatArray,
    theta_lo: FloatArray,
    theta_hi: FloatArray,
    disturbance_bound: FloatArray,
    noise_bound: FloatArray,
    update_every: int = 1,
    float: str = "f64",
    gravity: Optional[Sequence[float]] = None,
) -> dict[str, Any]:
    """Set-membership identification (SPEC §6) on samples of shape (n, m) — e.g.
    `Flight.samples` — for "drag3d" (m = 3, p = 1; `gravity`, default [0, 0, -9.81]) or
    "wing_rock" (m = 1, p = 4), from the prior box [theta_lo, theta_hi] (p,), with the
    disturbance bound D and the noise bound N per output (m,); an update (2p LPs over the
    window of the last 32 samples) after every `update_every` samples (0 is taken as 1).
    `model` may also be spelt "wing-rock".

    Returns {"theta_lo": (k+1, p), "theta_hi": (k+1, p), "sample": (k+1,) int64,
    "status": list of k str}: row 0 is the prior (`sample` −1), row j the box after update j
    and the index of the last sample it saw; `status[j-1]` is that update's outcome:
    "shrunk", "unchanged", "nothing_to_do" (no sample could cut the box), "solver_limit" (an
    LP stopped early; a sound, looser bound was kept) or "inconsistent" (the samples and the
    box provably disagree: D, N or the model was violated; the box is kept)."""

def hil(
    scenario: Scenario,
    noise_over_d: float = 0.0,
    seed: int = 1,
    drop: float = 0.0,
    corrupt: float = 0.0,
    duplicate: float = 0.0,
    delay: float = 0.0,
    record_trace: bool = True,
) -> dict[str, Any]:
    """ADTMPC host in the loop (SPEC §7) over a faulty link (each probability in [0, 1]; the
    seed also draws the faults): `harness hil`'s summary.json as a dict — among its keys
    `violations`, `collisions`, `replans`, `truth_always_inside`, `final_theta_lo`/`_hi`,
    `reduction_percent`, `arrivals`, `plans`, `link_down`/`link_up` (frames dropped,
    corrupted, duplicated, delayed), `accepted_corrupt_frames`, `missing_commands`, `nacks`
    (README, `harness hil`) — with "trace" ({"t": (n,), "y", "ydot", "u", "d": (n, m)}: every
    control period) when `record_trace`."""
